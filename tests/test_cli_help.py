"""``pumactl --help`` and every command's ``--help``, byte for byte.

The texts in ``tests/data/cli_help/`` were written by the single-module ``pumactl/cli.py``
just before it became the package ``pumactl/cli/`` (one module per command): the split
changed no option, default or word. An issue that adds an option changes its command's file
here in the same commit (``PUMACTL_UPDATE_HELP=1 python -m pytest tests/test_cli_help.py``
rewrites them; the diff then shows exactly what a user sees change).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HELP_DIR = Path(__file__).parent / "data" / "cli_help"
COMMANDS = ["simulate", "bench", "reproduce", "video", "view", "surface", "sweep", "tune",
            "study", "perf", "ik", "fk"]

# One fresh interpreter prints every help text (argparse wraps to COLUMNS: fixed here).
_SCRIPT = r"""
import contextlib, io, json, sys
from pumactl.cli import main
out = {}
for command in json.loads(sys.argv[1]):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            main(([command] if command else []) + ["--help"])
        except SystemExit as exc:
            assert exc.code == 0, exc.code
    out[command or "pumactl"] = buf.getvalue()
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def help_texts() -> dict[str, str]:
    env = {**os.environ, "COLUMNS": "100"}
    done = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(["", *COMMANDS])],
                          capture_output=True, text=True, env=env, timeout=120, check=True)
    return json.loads(done.stdout)


@pytest.mark.parametrize("name", ["pumactl", *COMMANDS])
def test_help_is_byte_identical_to_the_recorded_text(help_texts: dict[str, str],
                                                     name: str) -> None:
    path = HELP_DIR / f"{name}.txt"
    if os.environ.get("PUMACTL_UPDATE_HELP") == "1":
        path.write_text(help_texts[name], encoding="utf-8")
    assert help_texts[name] == path.read_text(encoding="utf-8")


def test_every_command_has_its_own_module_with_its_options_and_handler() -> None:
    import importlib

    from pumactl.cli import parser

    assert [m.__name__.rpartition(".")[2] for m in parser.COMMANDS] == COMMANDS
    for name in COMMANDS:
        module = importlib.import_module(f"pumactl.cli.{name}")
        assert callable(module.add_parser) and callable(module.run)
        sub = parser.options.Parser(prog="x").add_subparsers(dest="command")
        module.add_parser(sub)
        assert sub.choices[name].get_default("func") is module.run


def test_importing_the_command_line_loads_no_numpy() -> None:
    """Ctrl-C while the command starts is handled by main only if importing the CLI is cheap."""
    code = "import sys, pumactl.cli; print('numpy' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=True)
    assert done.stdout.strip() == "False"
