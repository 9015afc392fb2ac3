"""One steady RANS case: the vehicle at a body velocity (u, v, w, p, q, r), its hydrodynamic wrench.

The case is posed in the body frame, the mesh being the hull's (COM at the origin, body axes):

- translation (u, v, w): the far field carries the water past the body at ``-(u, v, w)``
  (``freestreamVelocity`` / ``freestreamPressure``: inflow or outflow by the local flux, so one
  mesh serves every direction);
- rotation (p, q, r): a multiple-reference-frame (MRF) zone covering every cell rotates at
  ``omega = (p, q, r)`` about the COM; the velocity solved for is the absolute one (that of the
  water in the non-rotating frame), which is zero far away and ``omega x r`` on the hull;
- both: the two at once, plus the body frame's own acceleration. A body whose body-frame
  velocities are constant moves on a curved path: its COM accelerates at ``a = omega x v``
  (body axes). In the frame of the COM the water feels the fictitious force ``-a`` per unit
  mass; it is added as a uniform momentum source (``vectorSemiImplicitSource``, all cells).
  Without it the MRF term ``omega x U`` acting on the far-field velocity ``-v`` would need a
  pressure gradient ``rho omega x v`` across the domain that the far-field pressure condition
  cannot carry (the water far away is at rest, at uniform pressure).

Turbulence: k-omega SST with wall functions; k and omega at the far field from a turbulence
intensity and a mixing length. Water density rho and kinematic viscosity nu = mu / rho come
from the vehicle USD (``corl:water_density``, ``corl:water_viscosity``). The ``forces``
function object integrates pressure and viscous stress over the hull, about ``CofR (0 0 0)``
(the COM), with ``rhoInf = rho``: the force of the water on the body in N and N m, which is the
wrench table's wrench. The result is the mean over the last ``average`` iterations; the
standard deviation over the same window is kept as a convergence measure.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..io.openfoam import read_openfoam_forces
from .foam import FoamRunError, OpenFOAM, log_tail, run_tool
from .hull import PATCH
from .mesh import FARFIELD, ZONE, Mesh

__all__ = ["SolverSettings", "Fluid", "write_case", "write_numerics", "run_case", "case_kind", "CaseFailed"]

ZERO_TOL = 1e-12


class CaseFailed(FoamRunError):
    """A case did not give a usable wrench (solver error, divergence, timeout); names the case."""


@dataclass(frozen=True)
class Fluid:
    rho: float  # [kg/m^3]
    nu: float  # [m^2/s] kinematic viscosity

    @classmethod
    def from_vehicle(cls, vehicle) -> "Fluid":
        return cls(rho=float(vehicle.water_density), nu=float(vehicle.water_viscosity) / float(vehicle.water_density))


@dataclass(frozen=True)
class SolverSettings:
    """simpleFoam settings of a case. A retry uses ``retry_relax`` times the relaxation and no SIMPLEC."""

    iterations: int = 600  # SIMPLE iterations at most (stops earlier when the residuals are met)
    average: int = 100  # final iterations averaged for the wrench
    relax_u: float = 0.9  # translation only (SIMPLEC)
    relax_p: float = 1.0
    relax_turb: float = 0.7
    relax_u_rotating: float = 0.5  # with an MRF zone (SIMPLE; SIMPLEC oscillates there)
    relax_p_rotating: float = 0.2
    residual_p: float = 1e-4
    residual_u: float = 1e-5
    residual_turb: float = 1e-5
    turbulence_intensity: float = 0.01
    mixing_length: float = 0.07  # / hull length
    conv_tol: float = 0.01  # converged: window drift <= conv_tol * max(|mean|, conv_floor * scale)
    conv_floor: float = 0.1
    retry_relax: float = 0.6
    frame_acceleration: bool = True  # translation + rotation: the body frame's acceleration (module docstring)
    timeout: float = 900.0  # [s] wall clock per attempt

    def validate(self) -> None:
        if self.iterations < 2 or not 1 <= self.average <= self.iterations:
            raise InputError(f"solver iterations must be >= 2 and 1 <= average <= iterations, got "
                             f"iterations={self.iterations}, average={self.average}")
        if self.timeout <= 0:
            raise InputError(f"case timeout must be > 0 s, got {self.timeout}")

    def as_dict(self) -> dict:
        return asdict(self)


def case_kind(velocity: Sequence[float]) -> str:
    """``linear`` (p = q = r = 0), ``angular`` (u = v = w = 0) or ``coupled``."""
    nu = np.asarray(velocity, dtype=np.float64)
    lin, ang = np.any(np.abs(nu[:3]) > ZERO_TOL), np.any(np.abs(nu[3:]) > ZERO_TOL)
    return "coupled" if (lin and ang) else ("angular" if ang else "linear")


def _reference_speed(velocity: np.ndarray, length: float) -> float:
    return float(np.linalg.norm(velocity[:3]) + 0.5 * length * np.linalg.norm(velocity[3:]))


def write_numerics(case_dir: str | Path, rotating: bool, settings: SolverSettings | None = None,
                   attempt: int = 1) -> None:
    """system/fvSchemes and system/fvSolution (second-order upwind for U, first order for k, omega)."""
    from foamlib import FoamFile

    s = settings or SolverSettings()
    case_dir = Path(case_dir)
    with FoamFile(case_dir / "system" / "fvSchemes") as f:
        f["ddtSchemes"] = {"default": "steadyState"}
        f["gradSchemes"] = {"default": ("Gauss", "linear"), "grad(U)": ("cellLimited", "Gauss", "linear", 1)}
        f["divSchemes"] = {"default": "none", "div(phi,U)": ("bounded", "Gauss", "linearUpwindV", "grad(U)"),
                           "div(phi,k)": ("bounded", "Gauss", "upwind"),
                           "div(phi,omega)": ("bounded", "Gauss", "upwind"),
                           "div((nuEff*dev2(T(grad(U)))))": ("Gauss", "linear")}
        f["laplacianSchemes"] = {"default": ("Gauss", "linear", "limited", 0.5)}
        f["interpolationSchemes"] = {"default": "linear"}
        f["snGradSchemes"] = {"default": ("limited", 0.5)}
        f["wallDist"] = {"method": "meshWave"}
    relax_u = s.relax_u_rotating if rotating else s.relax_u
    relax_p = s.relax_p_rotating if rotating else s.relax_p
    relax_t = s.relax_turb
    consistent = not rotating
    if attempt > 1:
        relax_u, relax_p, relax_t = (x * s.retry_relax for x in (relax_u, relax_p, relax_t))
        consistent = False
    with FoamFile(case_dir / "system" / "fvSolution") as f:
        f["solvers"] = {
            "p": {"solver": "GAMG", "smoother": "GaussSeidel", "tolerance": 1e-7, "relTol": 0.05},
            '"(U|k|omega)"': {"solver": "smoothSolver", "smoother": "GaussSeidel", "tolerance": 1e-8, "relTol": 0.1,
                              "nSweeps": 1}}
        f["SIMPLE"] = {"nNonOrthogonalCorrectors": 0, "consistent": consistent, "pRefCell": 0, "pRefValue": 0,
                       "residualControl": {"p": s.residual_p, "U": s.residual_u, '"(k|omega)"': s.residual_turb}}
        f["relaxationFactors"] = {"equations": {"U": relax_u, '"(k|omega)"': relax_t}, "fields": {"p": relax_p}}


def write_case(case_dir: str | Path, mesh: Mesh, velocity: Sequence[float], fluid: Fluid,
               settings: SolverSettings | None = None, attempt: int = 1) -> Path:
    """Write a runnable simpleFoam case for ``velocity`` (u, v, w, p, q, r) into ``case_dir`` (made anew);
    its ``constant/polyMesh`` links to the shared mesh."""
    from foamlib import Dimensioned, DimensionSet, FoamFieldFile, FoamFile

    s = settings or SolverSettings()
    s.validate()
    nu = np.asarray(velocity, dtype=np.float64).reshape(6)
    case_dir = Path(case_dir)
    if case_dir.exists():
        shutil.rmtree(case_dir)
    for d in ("0", "constant", "system"):
        (case_dir / d).mkdir(parents=True)
    os.symlink(mesh.polymesh.resolve(), case_dir / "constant" / "polyMesh")
    rotating = bool(np.any(np.abs(nu[3:]) > ZERO_TOL))
    u_far = (-nu[:3]).tolist()
    translating = bool(np.any(np.abs(nu[:3]) > ZERO_TOL))

    with FoamFile(case_dir / "system" / "controlDict") as f:
        for key, value in {"application": "simpleFoam", "startFrom": "startTime", "startTime": 0,
                           "stopAt": "endTime", "endTime": s.iterations, "deltaT": 1, "writeControl": "timeStep",
                           "writeInterval": s.iterations, "purgeWrite": 1, "writeFormat": "binary",
                           "writePrecision": 10, "writeCompression": False, "timeFormat": "general",
                           "timePrecision": 6, "runTimeModifiable": False}.items():
            f[key] = value
        f["functions"] = {"forces": {"type": "forces", "libs": ['"libforces.so"'], "writeControl": "timeStep",
                                     "writeInterval": 1, "patches": [PATCH], "rho": "rhoInf", "rhoInf": fluid.rho,
                                     "CofR": [0.0, 0.0, 0.0], "log": False}}
    write_numerics(case_dir, rotating, s, attempt)
    with FoamFile(case_dir / "constant" / "transportProperties") as f:
        f["transportModel"] = "Newtonian"
        f["nu"] = Dimensioned(fluid.nu, DimensionSet(length=2, time=-1))
    with FoamFile(case_dir / "constant" / "turbulenceProperties") as f:
        f["simulationType"] = "RAS"
        f["RAS"] = {"RASModel": "kOmegaSST", "turbulence": True, "printCoeffs": False}
    if rotating and translating and s.frame_acceleration:
        accel = np.cross(nu[3:], nu[:3])  # [m/s^2] of the COM, body axes
        with FoamFile(case_dir / "constant" / "fvOptions") as f:
            f["frameAcceleration"] = {"type": "vectorSemiImplicitSource", "active": True,
                                      "vectorSemiImplicitSourceCoeffs": {
                                          "selectionMode": "all", "volumeMode": "specific",
                                          "injectionRateSuSp": {"U": [(-accel).tolist(), 0.0]}}}
    if rotating:
        w = float(np.linalg.norm(nu[3:]))
        with FoamFile(case_dir / "constant" / "MRFProperties") as f:
            f["MRF1"] = {"cellZone": ZONE, "active": True, "nonRotatingPatches": [FARFIELD],
                         "origin": [0.0, 0.0, 0.0], "axis": (nu[3:] / w).tolist(), "omega": w}

    u_ref = max(_reference_speed(nu, mesh.hull_length), 1e-3)
    k = 1.5 * (s.turbulence_intensity * u_ref) ** 2
    omega = math.sqrt(k) / (0.09 ** 0.25 * s.mixing_length * mesh.hull_length)
    nut = k / omega

    def field(name, dims, internal, far, hull):
        ff = FoamFieldFile(case_dir / "0" / name)
        with ff:
            ff.class_ = "volVectorField" if isinstance(internal, list) else "volScalarField"
            ff.dimensions = dims
            ff.internal_field = internal
            ff["boundaryField"] = {FARFIELD: far, PATCH: hull}

    if translating:
        u_bc = {"type": "freestreamVelocity", "freestreamValue": u_far, "value": u_far}
        p_bc = {"type": "freestreamPressure", "freestreamValue": 0.0, "value": 0.0}
    else:  # pure rotation: water at rest far away
        u_bc = {"type": "fixedValue", "value": [0.0, 0.0, 0.0]}
        p_bc = {"type": "zeroGradient"}
    field("U", DimensionSet(length=1, time=-1), u_far, u_bc, {"type": "noSlip"})
    field("p", DimensionSet(length=2, time=-2), 0.0, p_bc, {"type": "zeroGradient"})
    field("k", DimensionSet(length=2, time=-2), k, {"type": "inletOutlet", "inletValue": k, "value": k},
          {"type": "kqRWallFunction", "value": k})
    field("omega", DimensionSet(time=-1), omega, {"type": "inletOutlet", "inletValue": omega, "value": omega},
          {"type": "omegaWallFunction", "value": omega})
    field("nut", DimensionSet(length=2, time=-1), nut, {"type": "calculated", "value": nut},
          {"type": "nutkWallFunction", "value": 0.0})
    return case_dir


def _solver_log(log: Path) -> dict:
    text = log.read_text(errors="replace") if log.is_file() else ""
    cpu = re.findall(r"ExecutionTime = ([\d.eE+-]+) s\s+ClockTime = ([\d.eE+-]+) s", text)
    met = re.search(r"SIMPLE solution converged in\s+(\d+)\s+iterations", text)
    return {"cpu_s": float(cpu[-1][0]) if cpu else float("nan"), "residuals_met": met is not None}


def run_case(case_dir: str | Path, mesh: Mesh, velocity: Sequence[float], fluid: Fluid, foam: OpenFOAM,
             settings: SolverSettings | None = None, attempt: int = 1, name: str = "", keep: bool = False) -> dict:
    """Write and run one case; its wrench and convergence record (a JSON-ready dict).

    Keys: ``velocity`` (6), ``wrench`` (6) [N, N m] mean over the window, ``wrench_std`` (6),
    ``wrench_drift`` (6: change of the mean between the window's halves), ``pressure`` and
    ``viscous`` (6) parts, ``iterations``, ``residuals_met``, ``converged`` (the residuals met
    their targets, or the drift of the force and the moment is within ``conv_tol`` of their
    magnitudes, floored at ``conv_floor`` times 1/2 rho U^2 A resp. that times L/2),
    ``cpu_s`` (solver CPU seconds), ``wall_s``, ``attempt``, ``kind``. A zero velocity gives a zero
    wrench without running the solver. Raises :class:`CaseFailed` naming the case (``name``) with
    the log's tail when the solver fails, diverges, times out or writes non-finite forces.
    """
    s = settings or SolverSettings()
    nu = np.asarray(velocity, dtype=np.float64).reshape(6)
    name = name or Path(case_dir).name
    if not np.all(np.isfinite(nu)):
        raise InputError(f"case {name}: velocity must be 6 finite numbers, got {nu.tolist()}")
    base = {"velocity": nu.tolist(), "kind": case_kind(nu), "attempt": attempt}
    if not np.any(np.abs(nu) > ZERO_TOL):
        z = [0.0] * 6
        return {**base, "wrench": z, "wrench_std": z, "wrench_drift": z, "pressure": z, "viscous": z, "iterations": 0,
                "residuals_met": True, "converged": True, "cpu_s": 0.0, "wall_s": 0.0, "solver": "none (zero velocity)"}
    case_dir = Path(case_dir)
    t0 = time.monotonic()
    write_case(case_dir, mesh, nu, fluid, s, attempt)
    log = case_dir / "log.simpleFoam"
    try:
        run_tool(foam, ["simpleFoam"], case_dir, log, timeout=s.timeout, what=f"case {name}")
        info = _solver_log(log)
        try:
            n_rows = read_openfoam_forces(case_dir, n_avg=1)["n_iterations"]
            n_avg = min(s.average, n_rows)  # the residuals can stop the solver early
            res = read_openfoam_forces(case_dir, velocity=nu, n_avg=n_avg)
            n_late = max(1, n_avg // 2)
            late = read_openfoam_forces(case_dir, n_avg=n_late)["wrench"]
        except InputError as e:
            raise CaseFailed(f"case {name}: no usable forces ({e})", log_tail(log)) from None
    except CaseFailed:
        raise
    except FoamRunError as e:
        raise CaseFailed(str(e), e.log_tail, timed_out=e.timed_out) from None
    finally:
        if not keep:
            shutil.rmtree(case_dir, ignore_errors=True)
    w, sd = res["wrench"], res["wrench_std"]
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(sd))):
        raise CaseFailed(f"case {name}: non-finite wrench {w.tolist()}", "")
    scale_f = 0.5 * fluid.rho * _reference_speed(nu, mesh.hull_length) ** 2 * mesh.hull_area
    scale_m = scale_f * 0.5 * mesh.hull_length
    early = (n_avg * w - n_late * late) / (n_avg - n_late) if n_avg > n_late else late
    drift = np.abs(late - early)  # change of the mean between the window's halves
    ok_f = drift[:3].max() <= s.conv_tol * max(np.linalg.norm(w[:3]), s.conv_floor * scale_f)
    ok_m = drift[3:].max() <= s.conv_tol * max(np.linalg.norm(w[3:]), s.conv_floor * scale_m)
    return {**base, "wrench": w.tolist(), "wrench_std": sd.tolist(), "wrench_drift": drift.tolist(),
            "pressure": None if res["pressure"] is None else res["pressure"].tolist(),
            "viscous": None if res["viscous"] is None else res["viscous"].tolist(),
            "iterations": int(res["n_iterations"]), "residuals_met": info["residuals_met"],
            "converged": bool(info["residuals_met"] or (ok_f and ok_m)), "cpu_s": info["cpu_s"],
            "wall_s": round(time.monotonic() - t0, 3), "solver": "simpleFoam kOmegaSST" + (" MRF" if nu[3:].any() else "")}

