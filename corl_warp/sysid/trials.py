"""Synthetic identification trials made by the Simulator, written as trajectory logs.

Two generators, each running all trials of one call as parallel worlds of one
:class:`~corl_warp.simulator.Simulator`:

- :func:`coastdown_trials`: the CORL-AUV paper's coast-down protocol. Along
  one body axis and direction, drive from rest with a constant body wrench until near the
  steady speed, cut every thruster, drift to near rest. The wrench is the model's own
  steady load at the target speed (hydrodynamic + hydrostatic + weight, evaluated level,
  through the Simulator), so the drive reaches that speed whatever the drag effects are;
  thrusts come from the allocation pseudo-inverse of ``Vehicle.allocation_matrix()`` and
  commands from the inverse of the nominal thrust curve (docs/spec/vehicle.md).
- :func:`excitation_trials`: random step sequences or multisines of the body wrench on
  all thrusters (allocated the same way), with coasting segments, for fits that need a
  known force (added mass, thruster effects) and for diagnosis.

Sensor noise (:data:`REALISTIC_NOISE`): white Gaussian, position 5 mm, body velocity
5 mm/s, angular rate 3 mrad/s, attitude 2 mrad (a small random rotation); ``noise`` is
``"realistic"`` (scale 1), ``"none"`` (0) or a number scaling all of them. Rows are logged
at every control step ``dt`` with the command held over the step (zero-order hold, as the
log format says).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import InputError
from ..rotations import quat_mul, quat_to_matrix
from ..thrust import thrust_to_command

__all__ = [
    "REALISTIC_NOISE",
    "TRANS_SPEEDS",
    "ROT_SPEEDS",
    "AXES",
    "noise_scale",
    "allocate",
    "commands_for_wrench",
    "add_sensor_noise",
    "coastdown_trials",
    "excitation_trials",
    "write_trials",
]

AXES = ("u", "v", "w", "p", "q", "r")
REALISTIC_NOISE = {"position": 0.005, "velocity": 0.005, "rate": 0.003, "attitude": 0.002}  # m, m/s, rad/s, rad
TRANS_SPEEDS = (0.2, 1.0)  # [m/s] range of coast-down start speeds, u v w
ROT_SPEEDS = (0.3, 1.2)  # [rad/s] p q r


def noise_scale(noise) -> float:
    """``"realistic"`` -> 1, ``"none"`` -> 0, a non-negative number -> itself."""
    if isinstance(noise, str):
        key = noise.strip().lower()
        if key == "realistic":
            return 1.0
        if key in ("none", "0"):
            return 0.0
        try:
            noise = float(key)
        except ValueError:
            raise InputError(f"noise must be 'realistic', 'none' or a non-negative scale, got '{noise}'") from None
    if noise is None:
        return 0.0
    s = float(noise)
    if not (np.isfinite(s) and s >= 0):
        raise InputError(f"noise scale must be a non-negative number, got {noise}")
    return s


# --------------------------------------------------------------------------- allocation

def allocate(vehicle, wrench: np.ndarray) -> np.ndarray:
    """Least-norm thrusts [N] (..., T) for body wrenches (..., 6) through pinv(allocation matrix)."""
    return np.asarray(wrench, dtype=np.float64) @ np.linalg.pinv(vehicle.allocation_matrix()).T


def commands_for_wrench(vehicle, wrench: np.ndarray, level: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Commands (..., T) for body wrenches (..., 6), and the factor (...,) each was scaled by.

    When the least-norm thrusts exceed ``level`` times a thruster's limit, the whole wrench is
    scaled down (keeping its direction) instead of saturating one thruster.
    """
    f = allocate(vehicle, wrench)
    fmax = np.where(f > 0, vehicle.thruster_max_fwd, vehicle.thruster_max_rev) * float(level)
    use = np.max(np.abs(f) / fmax, axis=-1)
    scale = np.where(use > 1.0, 1.0 / np.maximum(use, 1e-300), 1.0)
    return thrust_to_command(vehicle, f * scale[..., None]), scale


# --------------------------------------------------------------------------- noise

def add_sensor_noise(states: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """States (..., 13) plus white sensor noise of :data:`REALISTIC_NOISE` times ``scale``.

    Attitude noise is a body-frame rotation with components of standard deviation
    ``attitude`` [rad]: q_noisy = q * exp(delta / 2)."""
    out = np.array(states, dtype=np.float64, copy=True)
    if scale <= 0:
        return out
    n = REALISTIC_NOISE
    shape = out.shape[:-1]
    out[..., 0:3] += rng.normal(0.0, n["position"] * scale, shape + (3,))
    out[..., 7:10] += rng.normal(0.0, n["velocity"] * scale, shape + (3,))
    out[..., 10:13] += rng.normal(0.0, n["rate"] * scale, shape + (3,))
    half = 0.5 * rng.normal(0.0, n["attitude"] * scale, shape + (3,))
    ang = np.linalg.norm(half, axis=-1, keepdims=True)
    dq = np.concatenate([half * np.sinc(ang / np.pi), np.cos(ang)], axis=-1)
    q = quat_mul(out[..., 3:7], dq)
    out[..., 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


# --------------------------------------------------------------------------- running

def _run(model, commands: np.ndarray, dt: float, substeps: int, device) -> np.ndarray:
    """States (K + 1, N, 13) of N worlds from rest, level, at the origin under commands (K, N, T)."""
    from ..rollout import rollout
    from ..simulator import Simulator, identity_states

    sim = Simulator(model, num_worlds=commands.shape[1], device=device, dt=dt, substeps=substeps)
    return rollout(sim, identity_states(commands.shape[1]), commands)


def _steady_wrench(model, nu: np.ndarray, device) -> np.ndarray:
    """(N, 6) body wrench that holds the vehicle level at body velocities ``nu`` (N, 6): minus the
    model's hydrodynamic + hydrostatic load and weight there (evaluated through the Simulator)."""
    from ..simulator import Simulator, identity_states

    sim = Simulator(model, num_worlds=len(nu), device=device, check_every=0)
    sim.set_states(identity_states(len(nu), nu))
    load = sim.wrench(roles=("hydrostatic", "hydrodynamic"), added_mass=True).astype(np.float64)
    load[:, 2] -= sim.vehicle.mass * sim.gravity  # weight; level, so world = body frame
    return -load


@dataclass(frozen=True)
class _TrialSpec:
    trial: str
    group: str  # file stem the trial is written to


def _frames(specs: list[_TrialSpec], times: np.ndarray, states: np.ndarray, commands: np.ndarray,
            rng: np.random.Generator, scale: float) -> dict[str, pd.DataFrame]:
    """Logs (one DataFrame per group) from states (K + 1, N, 13) and commands (K, N, T)."""
    from ..rollout import log_frame

    noisy = add_sensor_noise(states, rng, scale)
    cmd_rows = np.concatenate([commands, commands[-1:]], axis=0)  # the last row's command: held (unused)
    groups: dict[str, list[pd.DataFrame]] = {}
    for k, spec in enumerate(specs):
        groups.setdefault(spec.group, []).append(log_frame(times, noisy[:, k], cmd_rows[:, k], trial=spec.trial))
    return {g: pd.concat(frames, ignore_index=True) for g, frames in groups.items()}


def coastdown_trials(model, axes=AXES, n_per_direction: int = 10, *, trans_speeds=TRANS_SPEEDS,
                     rot_speeds=ROT_SPEEDS, drive_time: float = 6.0, coast_time: float = 8.0,
                     feedback: float = 2.0, noise="realistic", seed: int = 0, dt: float = 0.02, substeps: int = 2,
                     device=None) -> dict[str, pd.DataFrame]:
    """Coast-down trials along ``axes`` (names of :data:`AXES`), ``n_per_direction`` per sign.

    Start speeds are spread evenly over ``trans_speeds`` [m/s] (u, v, w) or ``rot_speeds``
    [rad/s] (p, q, r). Each trial: ``drive_time`` [s] of driving from rest, then
    ``coast_time`` [s] with every command 0. The drive wrench is the model's steady
    hydrodynamic load at the target velocity, minus the hydrostatic load and weight at the
    current attitude (so a restoring moment does not stop a roll or pitch trial), plus a
    rate feedback ``feedback`` [1/s] times the rigid-body mass times the velocity error
    (``feedback=0``: constant commands, the level steady load). Returns
    ``{"coastdown_<axis>_pos": log, ...}``, one log (several trials, ``trial`` ids like
    ``u+3``) per axis and direction.

    With a restoring moment (the reference COB is 1 cm above the COM) roll and pitch do not
    coast like ``I w' = -k w`` (the paper's literal model): they swing back, a damped
    oscillation. :func:`corl_warp.sysid.coastdown.fit_coastdown` fits them with the vehicle's
    hydrostatics in the ODE (its default); leaving them out (``hydrostatics=False``) gets roll
    and pitch drag wrong, and says so.
    """
    from ..simulator import Simulator, identity_states
    from .replay import mass_matrix

    axes = _axes(axes)
    if n_per_direction < 1:
        raise InputError(f"n_per_direction must be >= 1, got {n_per_direction}")
    if drive_time <= 0 or coast_time <= 0 or dt <= 0 or feedback < 0:
        raise InputError("drive_time, coast_time and dt must be positive, feedback >= 0")
    specs, targets = [], []
    for i in axes:
        lo, hi = trans_speeds if i < 3 else rot_speeds
        if not 0 < lo <= hi:
            raise InputError(f"speed range for axis '{AXES[i]}' must satisfy 0 < lo <= hi, got ({lo}, {hi})")
        speeds = np.linspace(lo, hi, n_per_direction)
        for sign, tag in ((+1, "pos"), (-1, "neg")):
            for k, s in enumerate(speeds):
                specs.append(_TrialSpec(f"{AXES[i]}{'+' if sign > 0 else '-'}{k}", f"coastdown_{AXES[i]}_{tag}"))
                nu = np.zeros(6)
                nu[i] = sign * s
                targets.append(nu)
    targets = np.array(targets)
    vehicle = model.vehicle
    N, T = len(targets), vehicle.num_thrusters
    n_drive, n_coast = int(round(drive_time / dt)), int(round(coast_time / dt))
    sim = Simulator(model, num_worlds=N, device=device, dt=dt, substeps=substeps)
    sim.set_states(identity_states(N, targets))
    hydro = sim.wrench(roles=("hydrodynamic",), added_mass=True).astype(np.float64)  # level: body = world
    gain = feedback * np.diag(mass_matrix(vehicle))
    sim.set_states(identity_states(N))
    states = np.empty((n_drive + n_coast + 1, N, 13))
    commands = np.zeros((n_drive + n_coast, N, T))
    states[0] = sim.states()
    for k in range(n_drive + n_coast):
        if k < n_drive:
            R = quat_to_matrix(states[k][:, 3:7])
            static = sim.wrench(roles=("hydrostatic",)).astype(np.float64)
            load = np.concatenate([np.einsum("nji,nj->ni", R, static[:, :3]),
                                   np.einsum("nji,nj->ni", R, static[:, 3:])], axis=1)
            load[:, :3] -= vehicle.mass * sim.gravity * R[:, 2, :]
            wrench = -hydro - load + gain * (targets - states[k][:, 7:13])
            commands[k], _ = commands_for_wrench(vehicle, wrench)
        sim.set_commands(commands[k])
        sim.step()
        states[k + 1] = sim.states()
    times = dt * np.arange(n_drive + n_coast + 1)
    return _frames(specs, times, states, commands, np.random.default_rng(seed), noise_scale(noise))


def _axes(axes) -> list[int]:
    if isinstance(axes, str):
        axes = [a.strip() for a in axes.replace(",", " ").split()] if ("," in axes or " " in axes) else list(axes)
    out = []
    for a in axes:
        if a not in AXES:
            raise InputError(f"unknown axis '{a}' (axes: {', '.join(AXES)})")
        if AXES.index(a) not in out:
            out.append(AXES.index(a))
    if not out:
        raise InputError("no axes given")
    return out


EXCITATION_SPEEDS = np.array([0.8, 0.5, 0.4, 1.0, 1.0, 1.0])  # [m/s, rad/s] speeds whose drag sets the wrench scale
MIN_WRENCH = np.array([15.0, 15.0, 15.0, 1.5, 1.5, 1.5])  # [N, N m] floor when the model has little drag


def excitation_trials(model, n_trials: int = 4, duration: float = 30.0, *, kind: str = "steps",
                      amplitude: float = 1.0, hold=(0.3, 2.0), coast_fraction: float = 0.25,
                      frequencies=(0.05, 1.0), noise="realistic", seed: int = 0, dt: float = 0.02,
                      substeps: int = 2, device=None) -> dict[str, pd.DataFrame]:
    """Excitation trials on all thrusters, from rest: ``{"excitation": log}`` with ``n_trials`` trials.

    The body wrench per axis is scaled to the model's steady load at
    :data:`EXCITATION_SPEEDS` (at least :data:`MIN_WRENCH`) times ``amplitude``, allocated to
    thrusts by the pseudo-inverse (scaled down where a thruster would saturate).

    - ``kind="steps"``: piecewise-constant wrenches, each uniform in [-1, 1] per axis, held
      for a uniform random time in ``hold`` [s]; a step is a coast (all commands 0) with
      probability ``coast_fraction``.
    - ``kind="multisine"``: per axis a sum of 6 sines with random phases at frequencies
      log-spaced in ``frequencies`` [Hz], normalised to peak 1.
    - ``kind="mixed"``: trials alternate between the two.
    """
    if kind not in ("steps", "multisine", "mixed"):
        raise InputError(f"kind must be 'steps', 'multisine' or 'mixed', got '{kind}'")
    if n_trials < 1 or duration <= 0 or dt <= 0:
        raise InputError("n_trials must be >= 1 and duration, dt positive")
    lo, hi = hold
    if not 0 < lo <= hi:
        raise InputError(f"hold must satisfy 0 < lo <= hi, got {hold}")
    rng = np.random.default_rng(seed)
    vehicle = model.vehicle
    nominal = np.abs(_steady_wrench(model, np.diag(EXCITATION_SPEEDS), device)[np.arange(6), np.arange(6)])
    scale = np.maximum(nominal, MIN_WRENCH) * float(amplitude)
    K = int(round(duration / dt))
    t = dt * np.arange(K)
    wrench = np.zeros((K, n_trials, 6))
    specs = []
    for n in range(n_trials):
        this = kind if kind != "mixed" else ("steps" if n % 2 == 0 else "multisine")
        specs.append(_TrialSpec(f"{this}{n}", "excitation"))
        if this == "steps":
            k = 0
            while k < K:
                length = max(1, int(round(rng.uniform(lo, hi) / dt)))
                if rng.uniform() >= coast_fraction:
                    wrench[k:k + length, n] = rng.uniform(-1.0, 1.0, 6)
                k += length
        else:
            f = np.geomspace(frequencies[0], frequencies[1], 6)
            for a in range(6):
                s = np.sin(2 * math.pi * f[None, :] * t[:, None] + rng.uniform(0, 2 * math.pi, 6)).sum(axis=1)
                wrench[:, n, a] = s / np.abs(s).max()
    cmd, _ = commands_for_wrench(vehicle, wrench * scale)
    states = _run(model, cmd, dt, substeps, device)
    times = dt * np.arange(K + 1)
    return _frames(specs, times, states, cmd, rng, noise_scale(noise))


def write_trials(logs: dict[str, pd.DataFrame], out_dir, fmt: str = "csv", manifest: dict | None = None) -> list:
    """Write each log as ``out_dir/<name>.<fmt>`` (atomically, validated), and ``trials.json``."""
    import json
    from pathlib import Path

    from ..io.atomic import atomic_write_text
    from ..io.logs import validate_log, write_log

    out_dir = Path(out_dir)
    for name, df in logs.items():  # validate everything before writing anything
        validate_log(df, source=name)
    paths = [write_log(df, out_dir / f"{name}.{fmt}") for name, df in logs.items()]
    if manifest is not None:
        body = dict(manifest, files=[p.name for p in paths],
                    trials={name: sorted(set(df["trial"])) for name, df in logs.items()})
        atomic_write_text(out_dir / "trials.json", json.dumps(body, indent=2, default=str) + "\n")
    return paths
