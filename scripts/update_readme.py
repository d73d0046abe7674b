"""Regenerate the CLI synopsis in docs/cli.md (linked from the README's "The `pumactl`
command") from pumactl's argument parser.

    .venv/bin/python scripts/update_readme.py          # rewrite the block in docs/cli.md
    .venv/bin/python scripts/update_readme.py --check  # exit 1 if docs/cli.md is out of date

The synopsis is the fenced block between ``<!-- cli-synopsis:start -->`` and
``<!-- cli-synopsis:end -->``: one entry per sub-command, every option with its metavar or
choices, wrapped at 96 columns. ``tests/test_readme.py`` fails when the page's block differs
from what this script generates, so a change to the command line must come with a rerun of
this script.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "docs" / "cli.md"
"""The page that holds the synopsis (it moved there from README.md to keep the README short;
the name of this script stayed)."""
START = "<!-- cli-synopsis:start -->"
END = "<!-- cli-synopsis:end -->"
WIDTH = 96


def _option(action: argparse.Action) -> str:
    flag = max(action.option_strings, key=len)
    if action.nargs == 0:
        text = flag
    else:
        if action.metavar is not None:
            value = action.metavar if isinstance(action.metavar, str) else " ".join(
                action.metavar)
        elif action.choices is not None:
            value = "{" + ",".join(str(c) for c in action.choices) + "}"
        else:
            value = action.dest.upper()
        text = f"{flag} {value}"
    return text if action.required else f"[{text}]"


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise RuntimeError("the pumactl parser has no sub-commands")


def synopsis(parser: argparse.ArgumentParser | None = None) -> str:
    """The synopsis text (no fences): ``pumactl COMMAND [options]``, wrapped."""
    if parser is None:
        from pumactl.cli import build_parser

        parser = build_parser()
    commands = _subcommands(parser)
    width = max(len(name) for name in commands)
    lines = []
    for name, sub in commands.items():
        head = f"pumactl {name.ljust(width)}"
        indent = " " * (len(head) + 1)
        parts = [_option(a) for a in sub._actions
                 if a.option_strings and not isinstance(a, argparse._HelpAction)]
        parts += [a.metavar or a.dest for a in sub._actions if not a.option_strings]
        line = head
        for part in parts:
            if len(line) + 1 + len(part) > WIDTH and line.strip() != head.strip():
                lines.append(line)
                line = indent[:-1]
            line += " " + part
        lines.append(line)
    return "\n".join(lines) + "\n"


def block(text: str) -> str:
    return f"{START}\n```\n{text}```\n{END}"


def current(readme: str) -> str:
    """The page's synopsis block, markers included."""
    try:
        i = readme.index(START)
        j = readme.index(END, i) + len(END)
    except ValueError:
        raise SystemExit(f"docs/cli.md has no {START} … {END} block") from None
    return readme[i:j]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Regenerate the CLI synopsis in docs/cli.md.")
    p.add_argument("--check", action="store_true",
                   help="only check; exit 1 if docs/cli.md's synopsis is out of date")
    args = p.parse_args(argv)
    readme = README.read_text(encoding="utf-8")
    old = current(readme)
    new = block(synopsis())
    if args.check:
        if old != new:
            print("docs/cli.md's CLI synopsis is out of date: run "
                  "`.venv/bin/python scripts/update_readme.py`", file=sys.stderr)
            return 1
        return 0
    if old != new:
        from pumactl.io import atomic_write_text

        atomic_write_text(README, readme.replace(old, new))
        print("docs/cli.md: CLI synopsis updated")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
