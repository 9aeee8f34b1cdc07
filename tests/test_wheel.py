"""A built wheel installs into a fresh virtual env and ``uvpn-train`` runs from any directory.

The fresh env sees the test env's packages (torch 2.13.0 among them: no CUDA build is pulled) through a ``.pth``
file, so the wheel's dependencies are met without downloading (``pip check`` says so); the ``uvpn_rl`` package and
its ``uvpn-train`` script come from the wheel alone (the checkout is not importable there, and the test env's
editable install is not loaded: ``.pth`` files are only read in site directories).
"""

import json
import shutil
import site
import subprocess
import sys

import pytest

from tests.cli import ROOT, TINY, run


@pytest.mark.slow
def test_wheel_installs_and_uvpn_train_runs_from_any_directory(tmp_path):
    src = tmp_path / "src"  # build from a copy: the build leaves build/ and *.egg-info behind
    shutil.copytree(ROOT / "uvpn_rl", src / "uvpn_rl", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"), "."], cwd=src)
    (wheel,) = (tmp_path / "dist").glob("uvpn_rl-*.whl")

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    (purelib,) = venv.glob("lib/python*/site-packages")
    (purelib / "_test_env.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    python = venv / "bin" / "python"
    # --force-reinstall --no-deps: the test env's own uvpn_rl (same version) would otherwise count as installed;
    # pip check then proves every requirement of the wheel is met by what the fresh env sees
    run([*pip, "--python", str(python), "install", "--no-deps", "--force-reinstall", str(wheel)])
    check = subprocess.run([*pip, "--python", str(python), "check"], stdout=subprocess.PIPE, text=True)
    assert not [line for line in check.stdout.splitlines() if line.lower().startswith("uvpn")], check.stdout

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # NUMBA_DISABLE_JIT: a fresh install compiles every numba kernel on first use (about 40 s here); the
    # kernels are tested elsewhere, this checks the package, its data and its entry point
    clean = {"PYTHONPATH": "", "NUMBA_DISABLE_JIT": "1"}
    where = run([str(python), "-c", "import uvpn_rl; print(uvpn_rl.__file__)"], cwd=elsewhere, env=clean)
    assert where.stdout.strip().startswith(str(purelib)), where.stdout  # the wheel's copy, not the checkout
    run([str(venv / "bin" / "uvpn-train"), *TINY, "hydra.run.dir=run"], cwd=elsewhere, env=clean)
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["env_frames"] == 200 and summary["graph_size"] == 150
    assert (elsewhere / "run" / ".hydra" / "config.yaml").exists()  # the config came from pkg://uvpn_rl.conf
