"""CFD sweeps: killed and resumed (each case exactly once), the Ray path, plans and settings checks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from corl_warp.cfd.sweep import plan_from_samples, plan_from_table, run_sweep
from corl_warp.errors import InputError
from corl_warp.io.tables import read_wrench_table
from corl_warp.assets import REFERENCE_VEHICLE, resolve_asset

from _cfd_util import CLI_ARGS, SOLVER, SPEC, openfoam_or_skip

VEHICLE = resolve_asset(REFERENCE_VEHICLE)
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def foam():
    return openfoam_or_skip()


@pytest.fixture(scope="module")
def mesh_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


def _three_case_plan(path: Path) -> Path:
    path.write_text("case,u,v,w,p,q,r\nsurge,0.7,0,0,0,0,0\nheave,0,0,-0.5,0,0,0\nyaw,0,0,0,0,0,0.8\n")
    return path


def _finished(out: Path) -> list[Path]:
    """The finished cases' files (not the temporary files of a write in progress, ``.<name>.tmp-*.json``)."""
    return sorted(p for p in (out / "cases").glob("*.json") if not p.name.startswith("."))


def _processes_in(folder: Path) -> list[int]:
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if str(Path(os.readlink(p / "cwd"))).startswith(str(folder)):
                    pids.append(int(p.name))
            except OSError:
                continue
    return pids


@pytest.mark.parametrize("sig", [signal.SIGTERM, pytest.param(signal.SIGKILL, marks=pytest.mark.slow)],
                         ids=["SIGTERM", "SIGKILL"])
def test_sweep_killed_and_resumed_runs_each_case_once(foam, mesh_cache, tmp_path, sig):
    plan = _three_case_plan(tmp_path / "plan.csv")
    out, scratch = tmp_path / "out", tmp_path / "scratch"
    scratch.mkdir()
    cmd = [sys.executable, "-m", "corl_warp.cli", "cfd", "run", str(plan), "--out", str(out), "--workers", "2",
           "--mesh-cache", str(mesh_cache), "--scratch", str(scratch), "--no-progress", *CLI_ARGS]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    while not _finished(out):
        assert proc.poll() is None, proc.stdout.read().decode()
        assert time.monotonic() - t0 < 240, "no case finished in 240 s"
        time.sleep(0.05)
    proc.send_signal(sig)  # SIGTERM: solvers killed, table written, exit 130; SIGKILL: no handler runs
    rc = proc.wait(timeout=30)
    assert rc == (130 if sig == signal.SIGTERM else -signal.SIGKILL), proc.stdout.read().decode()
    first = {p.name: p.read_bytes() for p in _finished(out)}
    assert 1 <= len(first) < 3
    assert not (out / "failed").exists() or not list((out / "failed").iterdir())  # interrupted is not failed
    time.sleep(1.0)
    assert _processes_in(scratch) == [], "a solver outlived the killed sweep"

    rc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert rc.returncode == 0, rc.stdout + rc.stderr
    for name, data in first.items():  # finished before the kill: not run again
        assert (out / "cases" / name).read_bytes() == data
    t = read_wrench_table(out / "wrench_table.parquet")
    assert sorted(t["case"]) == ["heave", "surge", "yaw"] and t["case"].is_unique
    assert list(t["case"]) == ["surge", "heave", "yaw"]  # plan order
    assert t.set_index("case").loc["heave", "Fz"] > 0  # moving down (w < 0): the water pushes up
    assert [p.name for p in _finished(out)] == ["heave.json", "surge.json", "yaw.json"]
    assert not list((out / "cases").glob(".*")), "a temporary file was left behind"
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "3/3 cases finished (0 in this run)" in again.stdout, again.stdout + again.stderr


def test_ray_local_cluster_gives_the_local_results(foam, mesh_cache, tmp_path):
    ray = pytest.importorskip("ray", reason="the Ray backend needs the 'ray' package")
    plan = plan_from_table(_three_case_plan(tmp_path / "plan.csv"))
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}})
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"a local Ray runtime cannot start here ({type(e).__name__}: {e})")
    try:
        assert ray.cluster_resources().get("CPU") == 2
        res = run_sweep(plan, tmp_path / "ray", VEHICLE, SPEC, SOLVER, ray_address="auto", workers=2,
                        mesh_cache=mesh_cache, progress=False, foam=foam)
    finally:
        ray.shutdown()
    assert res.done == 3 and res.failed == {}
    local = run_sweep(plan_from_table(tmp_path / "plan.csv"), tmp_path / "local", VEHICLE, SPEC, SOLVER,
                      workers=2, mesh_cache=mesh_cache, progress=False, foam=foam)
    a, b = read_wrench_table(res.table), read_wrench_table(local.table)
    cols = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    np.testing.assert_allclose(a[cols].to_numpy(), b[cols].to_numpy(), rtol=1e-9, atol=1e-12)  # same solver, same mesh


def test_other_settings_in_the_same_folder_are_refused(foam, mesh_cache, tmp_path):
    plan = plan_from_samples("linear", 1, seed=5)
    out = tmp_path / "out"
    run_sweep(plan, out, VEHICLE, SPEC, SOLVER, mesh_cache=mesh_cache, progress=False, foam=foam)
    from dataclasses import replace

    with pytest.raises(InputError, match=r"holds results of other settings \(differing: mesh;"):
        run_sweep(plan, out, VEHICLE, replace(SPEC, level=2), SOLVER, mesh_cache=mesh_cache, progress=False,
                  foam=foam)
    grown = plan_from_samples("linear", 2, seed=5)  # same first case, one more
    assert grown.cases[0] == plan.cases[0]
    res = run_sweep(grown, out, VEHICLE, SPEC, SOLVER, mesh_cache=mesh_cache, progress=False, foam=foam)
    assert (res.done, res.ran) == (2, 1)


def test_plan_checks(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("u,v,w,p,q\n1,0,0,0,0\n")
    with pytest.raises(InputError, match=r"p\.csv: missing velocity column\(s\) r"):
        plan_from_table(p)
    p.write_text("case,u,v,w,p,q,r\na,1,0,0,0,0,0\na,2,0,0,0,0,0\n")
    with pytest.raises(InputError, match=r"data row 2 \(line 3\): case id 'a' repeats"):
        plan_from_table(p)
    p.write_text("u,v,w,p,q,r\n1,0,0,0,0,0\n,0,0,0,0,0\n0,0,0,abc,0,0\n")
    plan = plan_from_table(p)
    assert [c.kind for c in plan.cases] == ["linear"]
    assert ["data row 2 (line 3)" in plan.invalid[0][1], "p='abc'" in plan.invalid[1][1]] == [True, True]
    ids = [c.id for c in plan_from_samples("coupled", 3, seed=2).cases]
    assert ids == ["coupled-2-00000", "coupled-2-00001", "coupled-2-00002"]
