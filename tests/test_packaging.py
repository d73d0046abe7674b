"""The wheel built from the repository carries the model (assets/ at the top level) and every
pumactl module; a fresh virtual environment with only that wheel installed loads the model."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # build from a copy: setuptools writes build/ and *.egg-info into the source tree. Leave
    # out what tests write into the checkout meanwhile (another pytest-xdist worker): a file
    # of Hypothesis's example database removed while it is copied fails the copy.
    src = tmp_path_factory.mktemp("src") / "pumactl"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "out", "test-artifacts", "__pycache__", "*.egg-info",
        ".pytest_cache", ".ruff_cache", ".hypothesis", "MUJOCO_LOG.TXT", "*.mp4"))
    # --no-deps: build only our wheel, with the build backend pyproject.toml asks for (pip's
    # isolated build, as `pip wheel .` / `pip install .` do for a user).
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(out), str(src)], check=True, capture_output=True,
                   text=True)
    wheels = list(out.glob("pumactl-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_assets_live_at_the_top_level_of_the_repository() -> None:
    assert (ROOT / "assets" / "puma560.xml").is_file()
    assert (ROOT / "assets" / "scene.xml").is_file()
    assert not (ROOT / "pumactl" / "assets").exists()


def test_wheel_contains_the_model_files_and_every_module(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "pumactl/assets/puma560.xml" in names
    assert "pumactl/assets/scene.xml" in names
    # every sub-package of pumactl/ must be discovered: no source module may be missing
    sources = {p.relative_to(ROOT).as_posix() for p in (ROOT / "pumactl").rglob("*.py")}
    missing = sorted(sources - names)
    assert not missing, f"not in the wheel (see setup.py): {missing}"
    for name in ("assets/scene.xml", "assets/puma560.xml"):
        assert zipfile.ZipFile(wheel).read(f"pumactl/{name}") == (ROOT / name).read_bytes()
    # the replay page's scripts: vendored three.js with its licence, and the viewer
    for name in ("three.min.js", "three-LICENSE.txt", "replay.js"):
        path = ROOT / "pumactl" / "web" / name
        assert zipfile.ZipFile(wheel).read(f"pumactl/web/{name}") == path.read_bytes(), name
    # the compiled fuzzy feature and task-space kernels and the PD-CTC step (setup.py
    # builds them; their C sources stay out)
    for stem in ("pumactl/controllers/fuzzy/_features.", "pumactl/controllers/_task_kernel.",
                 "pumactl/controllers/_ctc_step."):
        assert any(n.startswith(stem) and n.endswith((".so", ".pyd")) for n in names), stem


def test_fresh_venv_with_only_the_wheel_loads_the_model(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    # the dependencies (mujoco, numpy, ...) come from this test's own environment through a
    # .pth file (no network); pumactl itself comes only from the wheel, which is first on the
    # path (the check below asserts it).
    venv.create(env_dir, with_pip=False, system_site_packages=False)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True
                          ).stdout.strip()
    # this environment's pip installs the wheel (only it, --no-deps) into the fresh venv
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, capture_output=True,
                   text=True)
    ours = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    Path(site, "deps.pth").write_text("\n".join(ours) + "\n")
    script = (
        "import pumactl, pumactl.model as m\n"
        "p = m.asset_path()\n"
        "assert str(p).startswith(" + repr(site) + "), p\n"
        "model = m.load_model(scene=True)\n"
        "from pumactl.controllers.fuzzy import _features, FuzzyEngine\n"
        "assert _features.__file__.startswith(" + repr(site) + "), _features.__file__\n"
        "assert FuzzyEngine().backend == 'c'\n"
        "from pumactl.controllers import _task_kernel, batched_laws\n"
        "assert _task_kernel.__file__.startswith(" + repr(site) + "), _task_kernel.__file__\n"
        "assert batched_laws.task_kernel_error() is None\n"
        "from pumactl.controllers import _ctc_step, ctc\n"
        "assert _ctc_step.__file__.startswith(" + repr(site) + "), _ctc_step.__file__\n"
        "assert ctc.pd_step_error() is None\n"
        "import pathlib, tempfile\n"
        "from pumactl import replay\n"  # the installed replay writes its scripts from the wheel
        "d = pathlib.Path(tempfile.mkdtemp())\n"
        "replay.write_replay(d, [{'time_s': [0.0, 0.1], 'q': [[0.0] * 6] * 2, 'q_d': None}])\n"
        "assert (d / 'replay' / 'three.min.js').stat().st_size > 500_000\n"
        "print(p, model.nq, model.ncam)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    run = subprocess.run([str(py), "-c", script], cwd=tmp_path, capture_output=True, text=True,
                         env=env)
    assert run.returncode == 0, run.stderr
    path, nq, ncam = run.stdout.split()
    assert Path(path).name == "scene.xml" and Path(path).parent.name == "assets"
    assert Path(path).parent.parent.name == "pumactl"
    assert int(nq) == 6 and int(ncam) >= 3
