"""This project's inertia-box step beside MuJoCo Warp (MJWarp) and MuJoCo C, on the same body and drag.

    python benchmarks/bench_peers.py --device cuda:0 --worlds 10000 100000 1000000
    python benchmarks/bench_peers.py --device cpu --worlds 1000 10000        # adds MuJoCo C (rollout)

The body is the reference vehicle (mass, inertia, water density and viscosity from its USD) as a free
body in MJCF, with MuJoCo's inertia-box fluid model (``<option density viscosity>``); buoyancy as
MuJoCo expresses it: ``gravcomp = rho V / m`` at the COM. Ours runs the same physics: ``buoyancy``
with its centre at the COM, then ``inertia_box``. One control step is dt = 0.02 s in two physics
substeps on both sides (MuJoCo: timestep 0.01 s, two ``step`` calls; contacts and constraints
disabled, as there are none). On CUDA both steps are replayed as CUDA graphs, as each project's own
examples do.

Before timing, both sides are checked on the same random states: the wrench each applies (ours:
``Simulator.wrench``; MuJoCo: ``qfrc_passive`` after ``forward``, torque rotated to the world
frame) must agree to ``WRENCH_RTOL``; otherwise the run stops. Env-steps/s is worlds / seconds per
control step (median of ``--repeat`` timed calls of ``--steps`` control steps).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save, timed  # noqa: E402

WRENCH_RTOL = 1e-3  # relative to the largest component: float32 kernels against each other / float64
DT = 0.02  # [s] control step
SUBSTEPS = 2


def mjcf(vehicle) -> str:
    """The reference vehicle as a free body under MuJoCo's inertia-box fluid model."""
    inertia = np.asarray(vehicle.inertia)
    diag = np.diag(inertia) if inertia.ndim == 2 else inertia
    gravcomp = vehicle.water_density * vehicle.volume / vehicle.mass
    return f"""
<mujoco>
  <option density="{vehicle.water_density}" viscosity="{vehicle.water_viscosity}" timestep="{DT / SUBSTEPS}"
          gravity="0 0 {-vehicle.gravity}" integrator="Euler">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="auv" gravcomp="{gravcomp:.9f}">
      <freejoint/>
      <inertial pos="0 0 0" mass="{vehicle.mass}" diaginertia="{diag[0]} {diag[1]} {diag[2]}"/>
      <geom type="sphere" size="0.05" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>"""


def our_simulator(num_worlds: int, device: str):
    from corl_warp import Simulator, model_from_effects

    model = model_from_effects([("buoyancy", {"cob": [0.0, 0.0, 0.0]}), "inertia_box"])
    return Simulator(model, num_worlds=num_worlds, device=device, dt=DT, substeps=SUBSTEPS, check_every=0)


def random_states(rng, n: int) -> np.ndarray:
    """(n, 13) states: position, unit quaternion (x, y, z, w), body velocities."""
    from corl_warp.simulator import identity_states

    s = identity_states(n)
    s[:, 0:3] = rng.uniform(-2, 2, (n, 3))
    q = rng.normal(size=(n, 4))
    s[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    s[:, 7:10] = rng.uniform(-1.5, 1.5, (n, 3))
    s[:, 10:13] = rng.uniform(-2.0, 2.0, (n, 3))
    return s


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """World-from-body rotation matrices (n, 3, 3) of quaternions (n, 4) in (x, y, z, w) order."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


def mujoco_qpos_qvel(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free-joint qpos (position, quaternion w x y z) and qvel (world linear, body angular)."""
    R = quat_matrix(states[:, 3:7].astype(np.float64))
    qpos = np.concatenate([states[:, 0:3], states[:, [6, 3, 4, 5]]], axis=1)
    qvel = np.concatenate([np.einsum("nij,nj->ni", R, states[:, 7:10]), states[:, 10:13]], axis=1)
    return qpos, qvel


def check_wrenches(device: str, n: int = 64, seed: int = 0) -> dict:
    """Max difference between our applied wrench and MJWarp's qfrc_passive on the same states."""
    import mujoco
    import mujoco_warp as mjw
    import warp as wp

    rng = np.random.default_rng(seed)
    states = random_states(rng, n)
    sim = our_simulator(n, device)
    sim.set_states(states)
    ours = sim.wrench(roles=("hydrostatic", "hydrodynamic"))
    m = mujoco.MjModel.from_xml_string(mjcf(sim.vehicle))
    qpos, qvel = mujoco_qpos_qvel(states)
    with wp.ScopedDevice(device):
        mm = mjw.put_model(m)
        dd = mjw.put_data(m, mujoco.MjData(m), nworld=n)
        dd.qpos.assign(qpos.astype(np.float32))
        dd.qvel.assign(qvel.astype(np.float32))
        mjw.forward(mm, dd)
        passive = dd.qfrc_passive.numpy().astype(np.float64)
    R = quat_matrix(states[:, 3:7].astype(np.float64))
    theirs = np.concatenate([passive[:, :3], np.einsum("nij,nj->ni", R, passive[:, 3:6])], axis=1)
    scale = np.maximum(1.0, np.abs(theirs).max(axis=1, keepdims=True))
    err = float((np.abs(ours - theirs) / scale).max())
    return {"worlds": n, "max_rel_error": err, "tolerance": WRENCH_RTOL, "ok": err <= WRENCH_RTOL}


def time_ours(n: int, device: str, steps: int, repeat: int) -> float:
    sim = our_simulator(n, device)
    sim.set_states(random_states(np.random.default_rng(1), n))
    return timed(lambda: sim.step(steps), device, repeat) / steps


def time_mjwarp(n: int, device: str, steps: int, repeat: int) -> float:
    import mujoco
    import mujoco_warp as mjw
    import warp as wp
    from corl_warp.assets import REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    m = mujoco.MjModel.from_xml_string(mjcf(load_vehicle(REFERENCE_VEHICLE)))
    qpos, qvel = mujoco_qpos_qvel(random_states(np.random.default_rng(1), n))
    with wp.ScopedDevice(device):
        mm = mjw.put_model(m)
        dd = mjw.put_data(m, mujoco.MjData(m), nworld=n)
        dd.qpos.assign(qpos.astype(np.float32))
        dd.qvel.assign(qvel.astype(np.float32))

        def control_step():
            for _ in range(SUBSTEPS):
                mjw.step(mm, dd)

        if wp.get_device(device).is_cuda:
            control_step()  # compile outside the capture
            with wp.ScopedCapture() as cap:
                control_step()
            graph = cap.graph

            def run():
                for _ in range(steps):
                    wp.capture_launch(graph)
        else:
            def run():
                for _ in range(steps):
                    control_step()

        return timed(run, device, repeat) / steps


def time_mujoco_c(n: int, steps: int, repeat: int, threads: int) -> float:
    """MuJoCo C through its rollout module: ``threads`` MjData, one per thread."""
    import mujoco
    from mujoco import rollout
    from corl_warp.assets import REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    m = mujoco.MjModel.from_xml_string(mjcf(load_vehicle(REFERENCE_VEHICLE)))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    qpos, qvel = mujoco_qpos_qvel(random_states(np.random.default_rng(1), n))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(m, spec)
    init = np.zeros((n, size))
    d = datas[0]
    for k in range(n):  # pack each world's state through MuJoCo's own state API
        d.qpos[:] = qpos[k]
        d.qvel[:] = qvel[k]
        mujoco.mj_getState(m, d, init[k], spec)
    nstep = steps * SUBSTEPS
    out = np.empty((n, nstep, size))
    samples = []
    with rollout.Rollout(nthread=threads) as r:
        for i in range(repeat + 1):
            t = time.perf_counter()
            r.rollout(m, datas, init, nstep=nstep, state=out)
            if i:  # the first call warms the pool
                samples.append(time.perf_counter() - t)
    samples.sort()
    return samples[len(samples) // 2] / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--worlds", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--steps", type=int, default=20, help="control steps per timed call")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=os.cpu_count(), help="MuJoCo C threads (CPU only)")
    ap.add_argument("--no-mujoco-c", action="store_true", help="skip MuJoCo C on the CPU")
    args = ap.parse_args()

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    env = environment(args.device)
    check = check_wrenches(args.device)
    print(f"wrench check on {check['worlds']} random states: max relative difference {check['max_rel_error']:.2e} "
          f"(tolerance {WRENCH_RTOL:g})", flush=True)
    if not check["ok"]:
        raise SystemExit("the two models disagree: not timing them")
    cpu = not wp.get_device(args.device).is_cuda
    rows, path = [], None
    print(f"{'worlds':>9s} {'ours steps/s':>14s} {'MJWarp steps/s':>15s} {'ratio':>7s}"
          + (f" {'MuJoCo C':>12s} {'ratio':>7s}" if cpu and not args.no_mujoco_c else ""))
    for n in args.worlds:
        row = {"worlds": n}
        for name, fn in (("ours", lambda: time_ours(n, args.device, args.steps, args.repeat)),
                         ("mjwarp", lambda: time_mjwarp(n, args.device, args.steps, args.repeat))):
            try:
                row[f"{name}_env_steps_per_s"] = n / fn()
            except Exception as e:  # out of memory and the like: report and go on
                row[f"{name}_error"] = str(e)
        if cpu and not args.no_mujoco_c:
            row["mujoco_c_threads"] = args.threads
            row["mujoco_c_env_steps_per_s"] = n / time_mujoco_c(n, args.steps, args.repeat, args.threads)
        ours = row.get("ours_env_steps_per_s", float("nan"))
        for peer in ("mjwarp", "mujoco_c"):
            if f"{peer}_env_steps_per_s" in row:
                row[f"ratio_vs_{peer}"] = ours / row[f"{peer}_env_steps_per_s"]
        rows.append(row)
        line = (f"{n:>9d} {ours:14.3e} {row.get('mjwarp_env_steps_per_s', float('nan')):15.3e} "
                f"{row.get('ratio_vs_mjwarp', float('nan')):7.2f}")
        if "mujoco_c_env_steps_per_s" in row:
            line += f" {row['mujoco_c_env_steps_per_s']:12.3e} {row['ratio_vs_mujoco_c']:7.2f}"
        print(line, flush=True)
        path = save("bench_peers", {"env": env, "settings": vars(args), "wrench_check": check, "results": rows}, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
