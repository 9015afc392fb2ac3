"""The sdm effect: every evaluation path equals torch's forward pass; range counting; vehicle checks."""

import dataclasses

import numpy as np
import pytest
import torch

from corl_warp import InputError, Simulator, load_model, model_from_effects
from corl_warp.cfd.sample import sample_wrench_table
from corl_warp.scenes.authoring import ThrusterDef, VehicleDef, write_vehicle_usd
from corl_warp.sdm.file import load_sdm
from corl_warp.sdm.train import SDMTrainConfig, train_sdm
from corl_warp.vehicle import load_vehicle

SDM_TOL = 1e-4  # relative to the largest |output|, as the issue asks


@pytest.fixture(scope="module")
def sdm_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("sdm")
    model = model_from_effects(["hull_drag"])
    sample_wrench_table(model, "linear", 1500, d / "L.csv", seed=0, progress=False)
    sample_wrench_table(model, "angular", 1500, d / "A.csv", seed=1, progress=False)
    torch.manual_seed(0)
    train_sdm(d / "L.csv", d / "A.csv", d / "sdm.pt", SDMTrainConfig(hidden=(64, 64), epochs=2, progress=False,
                                                                    device="cpu"))
    return d / "sdm.pt"


def torch_reference(path, nu):
    net, _ = load_sdm(path)
    with torch.no_grad():
        return net.double()(torch.from_numpy(np.asarray(nu, dtype=np.float64))).numpy()


def in_range_velocities(rng, n):
    return np.concatenate([rng.uniform(-0.95, 0.95, (n, 3)), rng.uniform(-1.4, 1.4, (n, 3))], axis=1)


@pytest.mark.parametrize("mode", ["torch", "mlp"])
def test_sdm_paths_equal_torch_forward(sdm_file, rng, mode):
    nu = in_range_velocities(rng, 40)
    sim = Simulator(model_from_effects([("sdm", {"weights": str(sdm_file), "mode": mode})]), num_worlds=40,
                    device="cpu", check_every=0)
    got = sim.hydro_wrench(nu)
    want = torch_reference(sdm_file, nu)
    assert np.abs(got - want).max() <= SDM_TOL * np.abs(want).max()


def test_held_layer1_variant_equals_torch_forward(sdm_file, rng):
    """The fused kernel that holds layer 1 in shared memory (a CUDA tuning option) computes the same."""
    from corl_warp.effects import sdm_mlp

    nu = in_range_velocities(rng, 40)
    m = model_from_effects([("sdm", {"weights": str(sdm_file), "mode": "mlp"})])
    m.effect("sdm").set_launch(dataclasses.replace(sdm_mlp.SDMLaunch.default("cpu"), hold_layer1=True))
    sim = Simulator(m, num_worlds=40, device="cpu", check_every=0)
    assert m.effect("sdm")._kernel is sdm_mlp.make_mlp_tile_kernel(64, 64, 16, 64, 64, "fp32", True)
    got = sim.hydro_wrench(nu)
    want = torch_reference(sdm_file, nu)
    assert np.abs(got - want).max() <= SDM_TOL * np.abs(want).max()


def test_bf16_fused_kernel_is_close_to_torch(sdm_file, rng):
    """precision = "bf16": layer-2 weights and activations in bfloat16, fp32 accumulation."""
    nu = in_range_velocities(rng, 40)
    sim = Simulator(model_from_effects([("sdm", {"weights": str(sdm_file), "mode": "mlp", "precision": "bf16"})]),
                    num_worlds=40, device="cpu", check_every=0)
    got = sim.hydro_wrench(nu)
    want = torch_reference(sdm_file, nu)
    err = np.abs(got - want).max() / np.abs(want).max()
    assert 1e-6 < err < 5e-3  # rounded (not fp32-exact), yet close: 8-bit mantissas, fp32 sums


def test_baked_sdm_is_close_inside_the_training_range(sdm_file, rng):
    nu = in_range_velocities(rng, 200)
    sim = Simulator(model_from_effects([("sdm", {"weights": str(sdm_file), "mode": "baked", "grid": 48})]),
                    num_worlds=200, device="cpu", check_every=0)
    got = sim.hydro_wrench(nu)
    want = torch_reference(sdm_file, nu)
    assert np.abs(got - want).max() <= 0.01 * np.abs(want).max()  # trilinear on a 48^3 grid
    assert (sdm_file.parent / "sdm.pt.bake48.npz").is_file()  # cached beside the weights


def test_out_of_range_velocities_are_counted(sdm_file):
    nu = np.zeros((5, 6))
    nu[0, 0] = 3.0  # far outside the linear range
    nu[1, 5] = -4.0  # outside the angular range
    nu[2, :3] = [0.2, 0.1, 0.0]
    for mode in ("torch", "baked"):
        m = model_from_effects([("sdm", {"weights": str(sdm_file), "mode": mode})])
        Simulator(m, num_worlds=5, device="cpu", check_every=0).hydro_wrench(nu)
        assert m.effect("sdm").out_of_range() == {"linear": 1, "angular": 1}


def test_sdm_of_another_vehicle_is_refused(sdm_file, tmp_path):
    vd = VehicleDef("other", 40.0, (1.0, 2.0, 2.5), 0.04, (0, 0, 0.01), (0.9, 0.5, 0.3),
                    thrusters=[ThrusterDef("t", (0, 0, 0), (1, 0, 0))])
    other = load_vehicle(write_vehicle_usd(vd, tmp_path / "other.usda"))
    with pytest.raises(InputError, match="vehicle"):
        model_from_effects([("sdm", {"weights": str(sdm_file)})], vehicle=other)


def test_model_file_finds_weights_relative_to_itself(sdm_file, tmp_path):
    import shutil

    shutil.copy(sdm_file, tmp_path / "w.pt")
    p = tmp_path / "m.toml"
    p.write_text('[[effect]]\nname = "sdm"\nweights = "w.pt"\nmode = "torch"\n')
    m = load_model(p)
    assert m.effect("sdm").folded.path == (tmp_path / "w.pt").resolve()
    p.write_text('[[effect]]\nname = "sdm"\nweights = "missing.pt"\n')
    with pytest.raises(InputError, match=r"m\.toml, line 3.*missing\.pt"):
        load_model(p)
    p.write_text('[[effect]]\nname = "sdm"\nweights = "w.pt"\nmode = "fast"\n')
    with pytest.raises(InputError, match=r"line 4.*mode.*auto, mlp, torch, baked"):
        load_model(p)


def test_training_uses_the_baked_sdm_unless_the_file_names_a_mode():
    """baked_for_training: an sdm effect of mode auto becomes its baked grid (the same weights, whose wrench
    matches the MLP's to the grid's interpolation error); an explicit mode and a model without an SDM are
    left as they are."""
    from corl_warp.assets import BOX_MODEL, SDM_MODEL
    from corl_warp.effects.sdm import baked_for_training, with_sdm_mode

    sdm = load_model(SDM_MODEL)
    baked, grid = baked_for_training(sdm)
    assert grid == 64 and baked.effect("sdm").values["mode"] == "baked" and sdm.effect("sdm").values["mode"] == "auto"
    assert baked.effect("sdm").values["weights"] == sdm.effect("sdm").values["weights"]
    for mode in ("torch", "mlp", "baked"):
        explicit = with_sdm_mode(sdm, mode)
        kept, g = baked_for_training(explicit)
        assert g is None and kept.effect("sdm").values["mode"] == mode
    box = load_model(BOX_MODEL)
    assert baked_for_training(box) == (box, None)
    # the baked grid's wrench against the MLP's (torch) on the same states, within the grid's error
    nu = np.random.default_rng(3).uniform(-0.6, 0.6, (64, 6))
    wrenches = []
    for m in (with_sdm_mode(sdm, "torch"), baked):
        wrenches.append(Simulator(m, num_worlds=64, device="cpu", check_every=0).hydro_wrench(nu))
    scale = np.abs(wrenches[0]).max()
    assert np.abs(wrenches[1] - wrenches[0]).max() < 0.01 * scale  # 0.4% here; the grid study: max 0.52 N of ~70 N
