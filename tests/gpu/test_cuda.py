"""CUDA checks, run on a GPU machine (skipped elsewhere): kernels, graph capture, SDM, CPU parity."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import reference as ref  # noqa: E402
from corl_warp import Simulator, model_from_effects  # noqa: E402
from corl_warp.simulator import identity_states  # noqa: E402

wp = pytest.importorskip("warp")
wp.init()
if not wp.is_cuda_available():
    pytest.skip("no CUDA device", allow_module_level=True)

DEV = "cuda:0"


def random_states(rng, n):
    s = identity_states(n)
    s[:, 0:3] = rng.uniform(-5, 5, (n, 3))
    s[:, 3:7] = ref.random_quats(rng, n)
    s[:, 7:10] = rng.uniform(-1.5, 1.5, (n, 3))
    s[:, 10:13] = rng.uniform(-2, 2, (n, 3))
    return s


def test_every_effect_on_cuda_matches_numpy(vehicle):
    rng = np.random.default_rng(3)
    n = 256
    states = random_states(rng, n)
    c = rng.uniform(5, 50, 6)
    C = rng.normal(scale=3, size=(6, 21))
    d_pos, d_neg = rng.uniform(5, 30, 6), rng.uniform(5, 30, 6)
    vc = np.array([0.2, -0.1, 0.05])
    effects = ["buoyancy", ("net_buoyancy", {"delta_B": 2.0}), ("cob_offset", {"delta_r": [0.003, 0.0, -0.002]}),
               ("linear_drag", {"d_pos": d_pos, "d_neg": d_neg}), ("quadratic_drag", {"c": c}),
               ("coupled_drag", {"C": C}), "inertia_box", ("current", {"v_c": vc})]
    sim = Simulator(model_from_effects(effects), num_worlds=n, device=DEV, check_every=0)
    sim.set_states(states)
    cmd = rng.uniform(-1, 1, (n, 6))
    sim.set_commands(cmd)
    got = sim.wrench(thrusters=True)
    rho_g_V = vehicle.water_density * vehicle.gravity * vehicle.volume
    I = np.diag(vehicle.inertia)
    want = np.zeros_like(got)
    for k, s in enumerate(states.astype(np.float64)):
        R = ref.quat_to_matrix(s[3:7])
        nu_r = s[7:13].copy()
        nu_r[:3] -= R.T @ vc
        tau = (ref.buoyancy(R, rho_g_V, vehicle.cob_from_com) + ref.net_buoyancy(R, 2.0)
               + ref.cob_offset(R, rho_g_V, np.array([0.003, 0.0, -0.002])) + ref.linear_drag(nu_r, d_pos, d_neg)
               + ref.quadratic_drag(nu_r, c) + ref.coupled_drag(nu_r, C)
               + ref.inertia_box(nu_r, vehicle.mass, I, vehicle.water_density, vehicle.water_viscosity)
               + ref.thruster_wrench(cmd[k], vehicle))
        want[k] = ref.world_wrench(R, tau)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-4 * np.abs(want).max())


def test_graph_capture_equals_eager_stepping():
    rng = np.random.default_rng(4)
    n = 512
    model = model_from_effects(["buoyancy", "inertia_box", ("added_mass", {"m_a": [5, 10, 20, 0.1, 0.2, 0.2]}),
                                ("thruster_lag", {"tau_lag": 0.1})])
    states = random_states(rng, n)
    cmd = rng.uniform(-1, 1, (n, 6))
    out = []
    for graph in (False, True):
        sim = Simulator(model, num_worlds=n, device=DEV, substeps=3, use_graph=graph, check_every=10)
        sim.set_states(states)
        sim.set_commands(cmd)
        sim.step(50)
        assert sim.use_graph == graph and sim.has_graph == graph
        out.append(sim.states())
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-6)


def test_surge_on_cuda_matches_the_cpu_trajectory(tmp_path):
    from test_surge_golden import DATA, STATE, run_surge

    from corl_warp.io.logs import read_log

    got = run_surge(tmp_path, DEV)
    want = read_log(DATA / "surge_log_cpu.csv")
    diff = np.abs(got[STATE].to_numpy() - want[STATE].to_numpy()).max()
    print(f"\nCUDA vs CPU surge trajectory (401 rows, 8 s): max |difference| = {diff:.3e}")
    assert diff < 1e-4


@pytest.fixture(scope="module")
def small_sdm():
    """The embedded reference SDM (3-1024-1024-6 x 2): the kernels the benchmarks use, compiled once."""
    from corl_warp.assets import REFERENCE_SDM

    return REFERENCE_SDM


@pytest.mark.parametrize("mode, precision, tol", [("mlp", "fp32", 1e-4), ("mlp", "tf32", 2e-3),
                                                     ("mlp", "bf16", 5e-3), ("torch", "fp32", 1e-4)])
def test_sdm_kernel_matches_torch_on_cuda(small_sdm, mode, precision, tol):
    import torch

    from corl_warp.sdm.file import load_sdm

    net, _ = load_sdm(small_sdm)
    rng = np.random.default_rng(5)
    n = 10_000
    nu = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.uniform(-1.5, 1.5, (n, 3))], 1).astype(np.float32)
    with torch.no_grad():
        want = net.double()(torch.from_numpy(nu).double()).numpy()
    sim = Simulator(model_from_effects([("sdm", {"weights": str(small_sdm), "mode": mode, "precision": precision})]),
                    num_worlds=n, device=DEV, check_every=0, use_graph=False)
    got = sim.hydro_wrench(nu)
    rel = np.abs(got - want).max() / np.abs(want).max()
    print(f"\nSDM {mode}/{precision} vs torch fp64 on CUDA: max relative error {rel:.2e}")
    assert rel < tol


def test_sdm_runs_inside_a_captured_graph(small_sdm):
    n = 10_000
    for mode in ("mlp", "baked"):
        model = model_from_effects(["buoyancy", ("sdm", {"weights": str(small_sdm), "mode": mode})])
        sims = [Simulator(model, num_worlds=n, device=DEV, use_graph=g, check_every=0) for g in (False, True)]
        for sim in sims:
            sim.set_states(identity_states(n, nu=np.tile([0.5, 0.1, 0, 0, 0, 0.3], (n, 1))))
            sim.set_commands(np.tile([0.5, 0.5, 0, 0, 0, 0], (n, 1)))
            sim.step(20)
        assert sims[1].has_graph
        np.testing.assert_allclose(sims[1].states(), sims[0].states(), rtol=0, atol=1e-5)


def test_sdm_trainer_graph_replay_equals_eager_steps(tmp_path):
    """The SDM trainer's CUDA-graph step trains the same nets as eager steps (same kernels)."""
    import warnings

    import torch
    from test_sdm_train import small_cfg, tables

    from corl_warp.sdm import train_sdm

    lin, ang = tables(3000, 2000)
    runs = {}
    for graph in (False, True):
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a failed capture warns: fail here instead
            runs[graph] = train_sdm(lin, ang, tmp_path / f"graph{graph}.pt",
                                    small_cfg(device=DEV, cuda_graph=graph, epochs=3))
    for a, b in zip(runs[True].model.parameters(), runs[False].model.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(runs[True].metadata["nets"]["lin"]["curve"]["val_loss"],
                               runs[False].metadata["nets"]["lin"]["curve"]["val_loss"], rtol=1e-4)
