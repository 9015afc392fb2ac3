"""A built wheel, installed into a fresh venv, carries the package data and works from an unrelated directory.

The wheel is built from a copy of the sources (``pip wheel --no-deps --no-build-isolation``), installed
with ``--no-deps`` into a new venv whose dependencies come from this interpreter's site-packages (a
``.pth`` file: the new venv's own site-packages, holding the wheel, comes first), and run from an
empty temporary directory with no PYTHONPATH, so nothing of the repository checkout can be found.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corl_warp import assets

REPO = Path(__file__).resolve().parents[1]
# The reference vehicle's figures (docs/spec/vehicle.md), for an independent check of the first step.
MASS = 25.90  # [kg]
DEAD_BAND, MAX_FWD = 0.08, 51.5  # thrust = 51.5 N s^2, s = (a - d) / (1 - d)
# The truth behind the example logs (the current the nominal model lacks; docs/diagnosis.md).
TRUE_CURRENT = (0.15, -0.08, 0.0)  # [m/s] world frame
CURRENT_ATOL = 0.03  # [m/s] recovered from one log with realistic noise


def _packaged_files() -> list[Path]:
    files = [assets.REFERENCE_VEHICLE, assets.REEF_SCENE, assets.TANK_SCENE, assets.BOX_MODEL,
             assets.LINEAR_SYSID_MODEL, assets.SDM_MODEL, assets.HULL_DRAG_MODEL, assets.PLANT_MODEL, assets.REFERENCE_SDM,
             assets.LINEAR_TABLE, assets.ANGULAR_TABLE, assets.COUPLED_TABLE, *assets.EXAMPLE_LOGS,
             assets.EXAMPLE_NOMINAL_MODEL, assets.EXAMPLE_TRUTH_MODEL]
    return [f for f in files if f.is_file()]  # the SDM weights may not be made yet (scripts/make_reference_data.sh)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(wheel, venv bin folder, clean environment) of the wheel installed into a fresh venv."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    shutil.copy2(REPO / "pyproject.toml", src)
    shutil.copy2(REPO / "README.md", src)
    shutil.copytree(REPO / "corl_warp", src / "corl_warp",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.npz", "*.ckpt"))
    run = dict(capture_output=True, text=True, timeout=600)
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(tmp / "dist")], cwd=src, **run)
    assert p.returncode == 0, p.stdout + p.stderr
    (wheel,) = (tmp / "dist").glob("corl_warp-*.whl")

    env_dir = tmp / "venv"
    p = subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], **run)
    assert p.returncode == 0, p.stderr
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / ("python.exe" if os.name == "nt" else "python")
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             **run).stdout.strip()
    deps = [p for p in sys.path if p.endswith(("site-packages", "dist-packages"))]
    (Path(purelib) / "_test_dependencies.pth").write_text("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    # --force-reinstall: the test venv's own (editable) corl_warp is visible through the .pth above, and
    # pip would otherwise call the requirement satisfied and install nothing
    p = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                        "--force-reinstall", str(wheel)], cwd=tmp, env=env, **run)
    assert p.returncode == 0, p.stdout + p.stderr
    env["PATH"] = str(bindir) + os.pathsep + env.get("PATH", "")
    return wheel, bindir, env


def test_wheel_holds_every_packaged_file(installed):
    wheel, _, _ = installed
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for f in _packaged_files():
            name = "corl_warp/" + f.relative_to(REPO / "corl_warp").as_posix()
            assert name in names, f"{name} missing from {wheel.name}"
            assert hashlib.sha256(z.read(name)).digest() == hashlib.sha256(f.read_bytes()).digest(), name
        assert "corl_warp/assets/__init__.py" in names
        assert not [n for n in names if n.endswith((".npz", ".ckpt"))], "caches in the wheel"


def test_installed_wheel_simulates_and_diagnoses_from_any_directory(installed, tmp_path):
    _, bindir, env = installed
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    run = dict(cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    p = subprocess.run([str(bindir / "python"), "-c", "import corl_warp; print(corl_warp.__file__)"], **run)
    assert p.returncode == 0, p.stderr
    assert Path(p.stdout.strip()).is_relative_to(bindir.parent), f"imported {p.stdout.strip()}, not the wheel"

    # simulate: a model file naming the packaged reference vehicle by its user-facing name
    (cwd / "m.toml").write_text('vehicle = "assets/usd/reference_auv.usda"\n'
                                '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "inertia_box"\n')
    a = 0.6
    pd.DataFrame({"t": [0.0], **{f"cmd{j}": [a if j < 2 else 0.0] for j in range(6)}}).to_csv(cwd / "cmds.csv",
                                                                                             index=False)
    cli = str(bindir / "corl-warp")
    p = subprocess.run([cli, "simulate", "--model", "m.toml", "--commands", "cmds.csv", "--out", "log.csv",
                        "--duration", "1.0"], **run)
    assert p.returncode == 0, p.stdout + p.stderr
    log = pd.read_csv(cwd / "log.csv")
    assert len(log) == 51 and np.isclose(log.t.iloc[-1], 1.0)
    # first step from rest: du = F dt / m with the two drive thrusters' thrust from the spec's curve
    thrust = 2 * MAX_FWD * ((a - DEAD_BAND) / (1 - DEAD_BAND)) ** 2
    np.testing.assert_allclose(log.u.iloc[1], thrust / MASS * 0.02, rtol=2e-3)
    assert log.u.iloc[-1] > log.u.iloc[10] > 0

    # the packaged model files resolve by name too (here: the inertia-box model)
    p = subprocess.run([cli, "simulate", "--model", "assets/models/box.toml", "--commands", "cmds.csv",
                        "--out", "box.csv", "--duration", "1.0"], **run)
    assert p.returncode == 0, p.stdout + p.stderr
    np.testing.assert_allclose(pd.read_csv(cwd / "box.csv")[["u", "q"]], log[["u", "q"]], rtol=1e-6, atol=1e-9)

    # diagnose: the tutorial's first step on a packaged example log finds the current the nominal lacks
    p = subprocess.run([cli, "diagnose", "assets/examples/logs/steps.csv", "--model", "assets/examples/nominal.toml",
                        "--out", "d1", "--replicates", "1"], **run)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "verdict: missing: current" in p.stdout
    report = json.loads((cwd / "d1" / "report.json").read_text())
    top = report["ranking"][0]
    assert top["effect"] == "current" and top["significant"]
    np.testing.assert_allclose(top["params"]["v_c"], TRUE_CURRENT, atol=CURRENT_ATOL)
    assert (cwd / "d1" / "report.html").is_file()


def test_installed_wheel_runs_the_main_job_from_any_directory(installed, tmp_path):
    """The main job (examples/train_sdm.py, copied out of the repository) on the wheel's packaged SDM
    model, a few iterations: its outputs name the packaged files and its evaluation ran."""
    _, bindir, env = installed
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    shutil.copy2(REPO / "examples" / "train_sdm.py", cwd / "main_job.py")
    p = subprocess.run([str(bindir / "python"), "main_job.py", "--out", "run", "--iterations", "2", "--envs", "32",
                        "--episodes", "2"], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    report = json.loads((cwd / "run" / "eval.json").read_text())
    assert report["episodes"] == 2 and 0.0 <= report["success_rate"] <= 1.0
    model = (cwd / "run" / "model.toml").read_text()
    assert 'vehicle = "assets/usd/reference_auv.usda"' in model  # the packaged vehicle, by its user-facing name
    assert (cwd / "run" / "policy.pt").is_file()
