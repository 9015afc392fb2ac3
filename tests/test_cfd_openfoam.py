"""OpenFOAM cases from the vehicle USD: hull STL, mesh, one case end to end, physics checks, bad input.

The physics cases run through the sweep (``run_sweep``), the code path of ``corl-warp cfd run``,
on a coarse mesh with short runs; the checks are properties any correct flow solution has
(drag opposes motion, drag ~ v^2 at high Reynolds number, a spinning body is braked, mirror
symmetry), not figures taken from this code.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from corl_warp.cfd.case import Fluid, SolverSettings, case_kind, write_case
from corl_warp.cfd.foam import OpenFOAMNotFound, find_openfoam
from corl_warp.cfd.hull import hull_from_vehicle
from corl_warp.cfd.mesh import build_mesh
from corl_warp.cfd.sweep import Plan, PlanCase, execute_case, plan_from_table, run_sweep
from corl_warp.cli import main
from corl_warp.errors import InputError
from corl_warp.assets import REFERENCE_VEHICLE, resolve_asset
from corl_warp.vehicle import load_vehicle

from _cfd_util import CLI_ARGS, SOLVER, SPEC, openfoam_or_skip

VEHICLE = resolve_asset(REFERENCE_VEHICLE)
L = 0.7  # [m] hull length of the reference vehicle (x extent)

PHYSICS = {  # id -> body velocity (u, v, w, p, q, r)
    "surge05": (0.5, 0, 0, 0, 0, 0),
    "surge10": (1.0, 0, 0, 0, 0, 0),
    "oblique": (0.4, -0.3, 0.2, 0, 0, 0),
    "yaw": (0, 0, 0, 0, 0, 1.0),
    "roll": (0, 0, 0, -1.2, 0, 0),
}


@pytest.fixture(scope="module")
def foam():
    return openfoam_or_skip()


@pytest.fixture(scope="module")
def mesh_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


@pytest.fixture(scope="module")
def physics(foam, mesh_cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("physics")
    plan = Plan([PlanCase(k, v, case_kind(v), k) for k, v in PHYSICS.items()])
    res = run_sweep(plan, out, VEHICLE, SPEC, SOLVER, workers=2, mesh_cache=mesh_cache, progress=False, foam=foam)
    assert res.failed == {} and res.done == len(PHYSICS)
    return {k: json.loads((out / "cases" / f"{k}.json").read_text()) for k in PHYSICS}


def test_hull_stl_is_the_usd_mesh_about_the_com(vehicle, tmp_path):
    import trimesh

    hull = hull_from_vehicle(vehicle)
    stl = tmp_path / "hull.stl"
    stl.write_text(hull.stl_text())
    m = trimesh.load(stl, force="mesh")
    assert m.is_watertight and m.volume > 0  # closed, outward normals
    # volume of the USD mesh by the divergence theorem, independent of trimesh
    v = vehicle.hull_vertices[vehicle.hull_faces]
    vol = abs(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) / 6.0
    assert m.volume == pytest.approx(vol, rel=1e-6)
    np.testing.assert_allclose(m.bounds, np.stack([vehicle.hull_vertices.min(0), vehicle.hull_vertices.max(0)])
                               - vehicle.com, atol=1e-7)
    assert stl.read_text().startswith("solid hull\n")


def _usd_with_hull(tmp_path, drop_faces=0, com=None):
    from pxr import Gf, Usd, UsdGeom

    path = tmp_path / "vehicle.usda"
    shutil.copyfile(VEHICLE, path)  # edit a copy: the shipped file's layer, if open elsewhere in the process, stays as it is
    stage = Usd.Stage.Open(str(path))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    if drop_faces:
        counts = list(mesh.GetFaceVertexCountsAttr().Get())
        idx = list(mesh.GetFaceVertexIndicesAttr().Get())
        mesh.GetFaceVertexCountsAttr().Set(counts[:-drop_faces])
        mesh.GetFaceVertexIndicesAttr().Set(idx[: -3 * drop_faces])
    if com is not None:
        body = stage.GetDefaultPrim()
        body.GetAttribute("physics:centerOfMass").Set(Gf.Vec3f(*com))
    stage.GetRootLayer().Save()
    return path


def test_hull_with_a_hole_is_refused_naming_the_vehicle_file(tmp_path):
    path = _usd_with_hull(tmp_path, drop_faces=1)
    with pytest.raises(InputError, match=r"vehicle\.usda.*not watertight: 3 open edge"):
        hull_from_vehicle(load_vehicle(path))


def test_com_offset_moves_the_stl(tmp_path):
    path = _usd_with_hull(tmp_path, com=(0.05, 0.0, -0.02))
    veh = load_vehicle(path)
    hull = hull_from_vehicle(veh)
    np.testing.assert_allclose(hull.bounds[1], veh.hull_vertices.max(0) - np.array([0.05, 0.0, -0.02]), atol=1e-6)


def test_missing_openfoam_is_a_clear_error(tmp_path, monkeypatch, capsys):
    with pytest.raises(OpenFOAMNotFound, match="apt-get install openfoam"):
        find_openfoam(path=str(tmp_path))
    if _have_openfoam():
        with pytest.raises(OpenFOAMNotFound, match="etc/controlDict"):
            find_openfoam(project_dir=str(tmp_path))
    plan = tmp_path / "plan.csv"
    plan.write_text("u,v,w,p,q,r\n1,0,0,0,0,0\n")
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["cfd", "run", str(plan), "--out", str(tmp_path / "out")]) == 1
    assert "OpenFOAM not found: blockMesh" in capsys.readouterr().err


def _have_openfoam():
    try:
        find_openfoam()
        return True
    except OpenFOAMNotFound:
        return False


def test_case_dictionaries(foam, mesh_cache, vehicle, tmp_path):
    """The written case holds what the physics needs (read back with foamlib)."""
    from foamlib import FoamCase

    mesh = build_mesh(hull_from_vehicle(vehicle), SPEC, foam, cache=mesh_cache)
    assert mesh.cells > 1000 and mesh.hull_faces > 100
    case = write_case(tmp_path / "c", mesh, (0.3, 0.1, 0.0, 0.0, 0.0, 0.8), Fluid.from_vehicle(vehicle), SOLVER)
    fc = FoamCase(case)
    forces = fc.control_dict["functions"]["forces"]
    assert forces["rhoInf"] == pytest.approx(vehicle.water_density)
    np.testing.assert_array_equal(forces["CofR"], [0, 0, 0])
    nu = fc.file("constant/transportProperties")["nu"]
    assert float(nu.value) == pytest.approx(vehicle.water_viscosity / vehicle.water_density)
    mrf = fc.file("constant/MRFProperties")["MRF1"]
    np.testing.assert_allclose(mrf["axis"], [0, 0, 1])
    assert mrf["omega"] == pytest.approx(0.8) and mrf["cellZone"] == "all"
    u = fc[0]["U"]
    np.testing.assert_allclose(u.boundary_field["farfield"]["freestreamValue"], [-0.3, -0.1, 0.0])
    assert fc.file("constant/turbulenceProperties")["RAS"]["RASModel"] == "kOmegaSST"
    assert (case / "constant" / "polyMesh").resolve() == mesh.polymesh.resolve()  # shared, not copied


def test_tiny_case_end_to_end_through_the_cli(foam, mesh_cache, tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text("case,u,v,w,p,q,r\nfwd,0.8,0,0,0,0,0\n")
    out = tmp_path / "out"
    rc = main(["cfd", "run", str(plan), "--out", str(out), "--mesh-cache", str(mesh_cache), "--no-progress",
               *CLI_ARGS])
    assert rc == 0, capsys.readouterr()
    from corl_warp.io.tables import read_wrench_table

    t = read_wrench_table(out / "wrench_table.parquet")
    assert list(t["case"]) == ["fwd"] and t["kind"].iloc[0] == "linear"
    assert t["Fx"].iloc[0] < 0 and t["iterations"].iloc[0] > 0 and t["cpu_s"].iloc[0] > 0
    for c in ("Fx_std", "Mz_std", "converged", "cells", "level"):
        assert c in t.columns
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["openfoam"].startswith("v") and prov["mesh"]["cells"] == t["cells"].iloc[0]
    assert read_wrench_table(out / "wrench_table.csv")["Fx"].iloc[0] == t["Fx"].iloc[0]


def test_force_opposes_velocity(physics):
    for k in ("surge05", "surge10", "oblique"):
        r = physics[k]
        f, v = np.array(r["wrench"][:3]), np.array(r["velocity"][:3])
        assert f @ v < -0.5 * np.linalg.norm(f) * np.linalg.norm(v), k  # within 60 deg of -v


def test_drag_grows_as_speed_squared(physics):
    ratio = physics["surge10"]["wrench"][0] / physics["surge05"]["wrench"][0]
    assert 3.5 < ratio < 4.5


def test_rotation_is_braked(physics):
    for k in ("yaw", "roll"):
        r = physics[k]
        m, w = np.array(r["wrench"][3:]), np.array(r["velocity"][3:])
        assert m @ w < 0, k
    assert physics["yaw"]["wrench"][5] < 0


def test_symmetric_case_has_no_off_axis_load(physics):
    """Surge of a hull symmetric about y = 0 and z = 0: side force, lift and moments vanish up to the
    window std and a small mesh asymmetry (snappyHexMesh does not keep the mirror symmetry exactly)."""
    r = physics["surge10"]
    w, sd = np.array(r["wrench"]), np.array(r["wrench_std"])
    fx = abs(w[0])
    for k in (1, 2):
        assert abs(w[k]) <= 3 * sd[k] + 0.005 * fx
    for k in (3, 4, 5):
        assert abs(w[k]) <= 3 * sd[k] + 0.005 * fx * L


def test_nan_row_and_diverging_case_are_reported_and_the_sweep_goes_on(foam, mesh_cache, tmp_path):
    plan_csv = tmp_path / "plan.csv"
    plan_csv.write_text("u,v,w,p,q,r\n0.6,0,0,0,0,0\n0,0,0,0,0,1\n0.2,nan,0,0,0,0\n")
    plan = plan_from_table(plan_csv)
    assert len(plan.cases) == 2 and "data row 3 (line 4)" in plan.invalid[0][1] and "v='nan'" in plan.invalid[0][1]
    # unstable relaxation (> 1) for the rotating cases only, also on the retry: the yaw case diverges
    bad = SolverSettings(iterations=120, average=40, relax_u_rotating=1.6, relax_p_rotating=1.8, retry_relax=1.0)
    out = tmp_path / "out"
    res = run_sweep(plan, out, VEHICLE, SPEC, bad, workers=2, mesh_cache=mesh_cache, progress=False, foam=foam)
    assert res.done == 1
    yaw = plan.cases[1].id
    assert set(res.failed) == {yaw, plan.invalid[0][0]}
    assert yaw in res.failed[yaw] and "diverged" in res.failed[yaw]
    rec = json.loads((out / "failed" / f"{yaw}.json").read_text())
    assert len(rec["attempts"]) == 2 and "simpleFoam" in rec["attempts"][-1]["log_tail"]


def test_timeout_then_retry_then_failure(foam, mesh_cache, vehicle, tmp_path):
    mesh = build_mesh(hull_from_vehicle(vehicle), SPEC, foam, cache=mesh_cache)
    slow = SolverSettings(iterations=5000, average=10, timeout=0.5)
    r = execute_case(PlanCase("slow", (1.0, 0, 0, 0, 0, 0), "linear", "test"), mesh, Fluid.from_vehicle(vehicle),
                     foam, slow, tmp_path)
    assert r["status"] == "failed" and [a["timed_out"] for a in r["attempts"]] == [True, True]
    assert "case slow: simpleFoam timed out after 0.5 s" in r["error"]
    assert list(tmp_path.iterdir()) == []  # case folders removed


def test_coupled_case_has_the_frame_acceleration_and_still_water_far_away(foam, mesh_cache, vehicle, tmp_path):
    """Surge + yaw: the COM accelerates at omega x v; with that fictitious force the far field stays at
    rest at uniform pressure (without it the MRF term would need a pressure gradient across the domain)."""
    from foamlib import FoamCase

    from corl_warp.cfd.case import run_case

    mesh = build_mesh(hull_from_vehicle(vehicle), SPEC, foam, cache=mesh_cache)
    nu = (0.6, 0.0, 0.0, 0.0, 0.0, 1.0)
    r = run_case(tmp_path / "c", mesh, nu, Fluid.from_vehicle(vehicle), foam, SOLVER, keep=True)
    case = FoamCase(tmp_path / "c")
    src = case.file("constant/fvOptions")["frameAcceleration"]["vectorSemiImplicitSourceCoeffs"]
    np.testing.assert_allclose(src["injectionRateSuSp"]["U"][0], -np.cross(nu[3:], nu[:3]))  # -(omega x v)
    p_far = np.asarray(case[-1]["p"].boundary_field["farfield"]["value"])
    half_width = 4.0 * L
    assert np.ptp(p_far) < 0.02 * 0.6 * 2 * half_width  # vs |a| x domain width [m^2/s^2]
    assert r["wrench"][0] < 0 and r["wrench"][5] < 0  # still braked in surge and yaw
