"""SDM: the trainer recovers a known wrench, resumes, and the file loader checks its metadata."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from corl_warp.errors import InputError
from corl_warp.io.tables import REQUIRED_COLUMNS, write_wrench_table
from corl_warp.sdm import (SDMTrainConfig, SurrogateDragModel, checkpoint_path, load_sdm, train_sdm,
                           vehicle_identity)

torch.set_num_threads(1)

VEHICLE = "test_auv.usda mass=25.9 kg volume=0.025977 m^3"
C_LIN = np.array([30.0, 50.0, 60.0])  # [N s^2/m^2] F_i = -c_i |v_i| v_i
K_MUNK = 5.0  # [N s^2/m] My = -k u w (a linear-velocity moment)
C_ANG = np.array([1.0, 2.0, 2.5])  # [N m s^2] M_i = -c_i |w_i| w_i
V_MAX, W_MAX = 1.0, 1.5  # [m/s], [rad/s] sampled range
FIT_REL_TOL = 0.05  # RMSE per output over the largest |value| of that output, held-out points


def true_wrench(nu: np.ndarray) -> np.ndarray:
    v, w = nu[:, :3], nu[:, 3:]
    out = np.zeros_like(nu)
    out[:, :3] = -C_LIN * np.abs(v) * v
    out[:, 3:] = -C_ANG * np.abs(w) * w
    out[:, 4] += -K_MUNK * v[:, 0] * v[:, 2]
    return out


def tables(n_lin: int, n_ang: int, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    lin = np.zeros((n_lin, 6))
    lin[:, :3] = rng.uniform(-V_MAX, V_MAX, (n_lin, 3))
    ang = np.zeros((n_ang, 6))
    ang[:, 3:] = rng.uniform(-W_MAX, W_MAX, (n_ang, 3))
    dfs = []
    for nu, kind in ((lin, "linear"), (ang, "angular")):
        df = pd.DataFrame(np.hstack([nu, true_wrench(nu)]), columns=list(REQUIRED_COLUMNS))
        df["kind"] = kind
        dfs.append(df)
    return dfs[0], dfs[1]


def small_cfg(**kw) -> SDMTrainConfig:
    base = dict(hidden=(16, 16), epochs=4, lr_linear=3e-3, lr_angular=3e-3, batch_linear=32, batch_angular=32,
                device="cpu", vehicle=VEHICLE, progress=False, seed=3)
    base.update(kw)
    return SDMTrainConfig(**base)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A model fit to the analytic wrench (shared by several tests)."""
    d = tmp_path_factory.mktemp("sdm")
    lin, ang = tables(3000, 2000)
    write_wrench_table(lin, d / "lin.csv")
    write_wrench_table(ang, d / "ang.parquet")
    cfg = SDMTrainConfig(hidden=(64, 64), epochs=20, lr_linear=2e-3, lr_angular=2e-3, batch_linear=64,
                         batch_angular=64, device="cpu", vehicle=VEHICLE, progress=False, seed=0)
    res = train_sdm(d / "lin.csv", d / "ang.parquet", d / "sdm.pt", cfg)
    return d, res


def test_defaults_are_the_paper_recipe():
    cfg = SDMTrainConfig()
    assert cfg.hidden == (1024, 1024) and cfg.activation == "relu" and cfg.epochs == 200
    assert (cfg.lr_linear, cfg.lr_angular, cfg.batch_linear, cfg.batch_angular) == (2e-3, 2e-4, 64, 32)
    assert (cfg.val_fraction, cfg.test_fraction) == (0.1, 0.1)


def test_recovers_quadratic_wrench(trained):
    d, res = trained
    assert res.finished and res.path == d / "sdm.pt" and not checkpoint_path(res.path).exists()
    model, md = load_sdm(res.path, expect_vehicle=VEHICLE)
    rng = np.random.default_rng(123)  # fresh held-out points, linear and angular velocity together
    nu = np.hstack([rng.uniform(-0.9 * V_MAX, 0.9 * V_MAX, (2000, 3)), rng.uniform(-0.9 * W_MAX, 0.9 * W_MAX, (2000, 3))])
    with torch.no_grad():
        pred = model(torch.as_tensor(nu, dtype=torch.float32)).double().numpy()
    true = true_wrench(nu)
    rel = np.sqrt(((pred - true) ** 2).mean(axis=0)) / np.abs(true).max(axis=0)
    assert np.all(rel < FIT_REL_TOL), rel
    # The stored test RMSE is of the same order as the error against the analytic wrench.
    lin = md["nets"]["lin"]
    assert lin["test_rmse"]["Fx"] < FIT_REL_TOL * C_LIN[0] * V_MAX ** 2


def test_metadata_contents(trained):
    d, res = trained
    md = res.metadata
    lin, ang = md["nets"]["lin"], md["nets"]["ang"]
    assert md["vehicle"] == VEHICLE and md["outputs"] == ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    assert lin["inputs"] == ["u", "v", "w"] and ang["inputs"] == ["p", "q", "r"]
    assert md["units"]["u"] == "m/s" and md["units"]["p"] == "rad/s" and md["units"]["Mz"] == "N m"
    assert lin["hidden"] == [64, 64] and md["hyperparameters"]["lr_angular"] == 2e-3
    assert lin["dataset"]["rows"] == 3000 and lin["dataset"]["rows_train"] == 2400
    assert lin["dataset"]["rows_val"] == 300 and lin["dataset"]["rows_test"] == 300
    import hashlib
    assert lin["dataset"]["sha256"] == hashlib.sha256((d / "lin.csv").read_bytes()).hexdigest()
    assert ang["dataset"]["sha256"] == hashlib.sha256((d / "ang.parquet").read_bytes()).hexdigest()
    for n, vmax in ((lin, V_MAX), (ang, W_MAX)):
        assert len(n["curve"]["train_loss"]) == len(n["curve"]["val_loss"]) == 20
        assert n["best_epoch"] == int(np.argmin(n["curve"]["val_loss"]))
        assert n["curve"]["val_loss"][n["best_epoch"]] < 0.1 * n["curve"]["val_loss"][0]
        lo, hi = np.array(n["training_range"]["min"]), np.array(n["training_range"]["max"])
        assert np.all(lo < -0.98 * vmax) and np.all(lo >= -vmax) and np.all(hi > 0.98 * vmax) and np.all(hi <= vmax)
        assert all(s > 0 for s in n["in_std"] + n["out_std"])


def test_weights_contract_for_other_backends(trained):
    """Plain Linear layers + the normalisation vectors reproduce forward() (what a Warp kernel computes)."""
    _, res = trained
    model = res.model
    nu = np.random.default_rng(5).uniform(-1, 1, (50, 6))
    expect = np.zeros((50, 6))
    for net, cols in (("lin", slice(0, 3)), ("ang", slice(3, 6))):
        assert isinstance(model.net(net), torch.nn.Sequential)
        n = {k: v.double().numpy() for k, v in model.normalisation(net).items()}
        h = (nu[:, cols] - n["in_mean"]) / n["in_std"]
        layers = model.linear_layers(net)
        for i, lay in enumerate(layers):
            h = h @ lay.weight.detach().double().numpy().T + lay.bias.detach().double().numpy()
            if i < len(layers) - 1:
                h = np.maximum(h, 0.0)
        expect += h * n["out_std"] + n["out_mean"]
    assert model.lin_net is model.net("lin") and model.ang_net is model.net("ang")
    with torch.no_grad():
        got = model(torch.as_tensor(nu, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(got, expect, rtol=1e-4, atol=1e-4 * np.abs(expect).max())


def test_resume_matches_uninterrupted(tmp_path):
    lin, ang = tables(400, 300, seed=1)
    full = train_sdm(lin, ang, tmp_path / "a.pt", small_cfg())
    part = train_sdm(lin, ang, tmp_path / "b.pt", small_cfg(max_epochs_this_run=2))
    ck = checkpoint_path(tmp_path / "b.pt")
    assert not part.finished and part.epochs_done == 2 and ck.exists() and not (tmp_path / "b.pt").exists()
    assert torch.load(ck, weights_only=True)["epoch"] == 2
    rest = train_sdm(lin, ang, tmp_path / "b.pt", small_cfg())
    assert rest.finished and not ck.exists()
    for net in ("lin", "ang"):
        assert rest.metadata["nets"][net]["curve"] == full.metadata["nets"][net]["curve"]
        assert rest.metadata["nets"][net]["best_epoch"] == full.metadata["nets"][net]["best_epoch"]
    for k, v in full.model.state_dict().items():
        assert torch.equal(v, rest.model.state_dict()[k]), k


def test_resume_refuses_other_inputs(tmp_path):
    lin, ang = tables(300, 300, seed=2)
    train_sdm(lin, ang, tmp_path / "m.pt", small_cfg(max_epochs_this_run=1))
    other = lin.copy()
    other.loc[0, "Fx"] += 1.0
    with pytest.raises(InputError, match=r"m\.pt\.ckpt: checkpoint was made from another linear table.*datasets\.lin\.sha256"):
        train_sdm(other, ang, tmp_path / "m.pt", small_cfg())
    with pytest.raises(InputError, match=r"m\.pt\.ckpt: checkpoint was made with lr_angular=0.003, this run has lr_angular=0.001"):
        train_sdm(lin, ang, tmp_path / "m.pt", small_cfg(lr_angular=1e-3))
    res = train_sdm(other, ang, tmp_path / "m.pt", small_cfg(resume=False, epochs=2))  # start over
    assert res.finished and len(res.metadata["nets"]["lin"]["curve"]["val_loss"]) == 2


def test_rows_selected_per_net(tmp_path):
    """One combined table for both nets: each net takes its rows; coupled rows are used by neither."""
    lin, ang = tables(200, 100, seed=4)
    coupled = lin.iloc[:30].copy()
    coupled[["p", "q", "r"]] = 0.5
    coupled["kind"] = "coupled"
    both = pd.concat([lin, ang, coupled], ignore_index=True)
    write_wrench_table(both, tmp_path / "all.csv")
    res = train_sdm(tmp_path / "all.csv", tmp_path / "all.csv", tmp_path / "m.pt", small_cfg(epochs=1))
    assert res.metadata["nets"]["lin"]["dataset"]["rows"] == 200
    assert res.metadata["nets"]["ang"]["dataset"]["rows"] == 100
    assert res.metadata["nets"]["lin"]["dataset"]["rows_in_table"] == 330
    with pytest.raises(InputError, match=r"angular table.*no rows with u = v = w = 0"):
        train_sdm(lin, lin, tmp_path / "n.pt", small_cfg(epochs=1))


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    lin, ang = tables(100, 100, seed=6)
    return train_sdm(lin, ang, d / "t.pt", small_cfg(epochs=1, hidden=(8,))).path


def _rewrite(src, dst, edit):
    blob = torch.load(src, weights_only=True)
    edit(blob)
    torch.save(blob, dst)
    return dst


def test_load_rejects_wrong_vehicle(tiny_file):
    model, md = load_sdm(tiny_file, expect_vehicle=VEHICLE)
    assert isinstance(model, SurrogateDragModel) and md["vehicle"] == VEHICLE
    with pytest.raises(InputError, match=r"t\.pt: metadata field 'vehicle' is 'test_auv\.usda.*other\.usda"):
        load_sdm(tiny_file, expect_vehicle="other.usda mass=27 kg volume=0.03 m^3")

    class V:  # a Vehicle-like object: identity from its file name, mass and volume
        path, mass, volume = "/x/test_auv.usda", 25.9, 0.025977

    assert vehicle_identity(V()) == VEHICLE
    load_sdm(tiny_file, expect_vehicle=V())


@pytest.mark.parametrize("field", ["format_version", "vehicle", "units", "outputs", "nets.ang.in_std",
                                   "nets.lin.training_range", "nets.lin.dataset.sha256", "nets.ang.curve",
                                   "nets.lin.best_epoch", "nets.ang.test_rmse", "hyperparameters"])
def test_load_rejects_missing_field(tiny_file, tmp_path, field):
    def drop(blob):
        parts = field.split(".")
        d = blob["metadata"]
        for p in parts[:-1]:
            d = d[p]
        del d[parts[-1]]

    bad = _rewrite(tiny_file, tmp_path / "bad.pt", drop)
    with pytest.raises(InputError, match=rf"bad\.pt: metadata field '{field}[.'a-zA-Z_]*" + r".*missing"):
        load_sdm(bad)


@pytest.mark.parametrize("field, value, match", [
    ("nets.lin.inputs", ["v", "u", "w"], r"'nets\.lin\.inputs' is \['v', 'u', 'w'\], expected \['u', 'v', 'w'\]"),
    ("units.u", "km/h", r"'units\.u' is 'km/h', expected 'm/s'"),
    ("format_version", 99, r"'format_version' is 99"),
    ("nets.ang.out_std", [1.0, 1.0, 0.0, 1.0, 1.0, 1.0], r"'nets\.ang\.out_std' must be positive"),
    ("nets.lin.in_mean", [0.0, 0.0], r"'nets\.lin\.in_mean' must be a list of 3 finite numbers"),
])
def test_load_rejects_wrong_field(tiny_file, tmp_path, field, value, match):
    def put(blob):
        parts = field.split(".")
        d = blob["metadata"]
        for p in parts[:-1]:
            d = d[p]
        d[parts[-1]] = value

    with pytest.raises(InputError, match=match):
        load_sdm(_rewrite(tiny_file, tmp_path / "bad.pt", put))


def test_load_rejects_weights_not_matching_metadata(tiny_file, tmp_path):
    bad = _rewrite(tiny_file, tmp_path / "bad.pt", lambda b: b["metadata"]["nets"]["lin"].update(hidden=[9]))
    with pytest.raises(InputError, match=r"bad\.pt: field 'state_dict\.lin_net\.0\.weight' has shape"):
        load_sdm(bad)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(InputError, match=r"junk\.pt: not a readable SDM file"):
        load_sdm(tmp_path / "junk.pt")
    with pytest.raises(InputError, match="does not exist"):
        load_sdm(tmp_path / "none.pt")


def test_cli_train(tmp_path, capsys):
    from corl_warp.cli import main

    lin, ang = tables(120, 120, seed=7)
    write_wrench_table(lin, tmp_path / "L.csv")
    write_wrench_table(ang, tmp_path / "A.csv")
    out = tmp_path / "SDM.pt"
    rc = main(["--device", "cpu", "sdm", "train", "--linear", str(tmp_path / "L.csv"), "--angular",
               str(tmp_path / "A.csv"), "--out", str(out), "--epochs", "1", "--hidden", "8", "8",
               "--lr-angular", "1e-3", "--batch-angular", "16", "--seed", "2", "--no-progress"])
    assert rc == 0 and out.exists()
    model, md = load_sdm(out)
    assert md["vehicle"].startswith("reference_auv.usda mass=25.9 kg")
    assert md["hyperparameters"]["hidden"] == [8, 8] and md["hyperparameters"]["lr_angular"] == 1e-3
    assert md["hyperparameters"]["batch_angular"] == 16 and md["hyperparameters"]["seed"] == 2
    assert "best epoch 0" in capsys.readouterr().out
    rc = main(["sdm", "train", "--linear", str(tmp_path / "missing.csv"), "--angular", str(tmp_path / "A.csv"),
               "--out", str(out), "--no-progress"])
    assert rc == 1  # InputError reported, no traceback


def test_outputs_zero_by_symmetry_are_not_blown_up_to_unit_variance():
    """A pure rotation of a centrally symmetric hull has zero net force: only round-off, which the
    output normalisation must not scale up to unit variance (it would dominate the loss)."""
    from corl_warp.sdm.train import OUTPUT_STD_FLOOR, output_std

    rng = np.random.default_rng(0)
    y = np.zeros((1000, 6))
    y[:, :3] = rng.normal(scale=1e-6, size=(1000, 3))  # round-off forces [N]
    y[:, 3:] = rng.normal(scale=[0.5, 1.0, 2.0], size=(1000, 3))  # moments [N m]
    s = output_std(y)
    np.testing.assert_allclose(s[3:], y[:, 3:].std(axis=0))  # real outputs keep their scale
    assert np.all(s[:3] >= OUTPUT_STD_FLOOR * 2.0 * 0.9)
    assert np.all((y[:, :3] / s[:3]).var(axis=0) < 1e-3)  # round-off no longer weighs in the loss


def test_padded_batches_equal_a_plain_minibatch_loop():
    """The trainer's fixed-size steps (a short last batch padded with a weight-0 row, so the step can be a
    CUDA graph) give the same epoch as the textbook loop: mse_loss over slices of the permutation."""
    from corl_warp.sdm.train import BatchStepper, NetData

    lin, _ = tables(203, 10, seed=5)  # 203 rows -> 162 train rows: batches of 32 end with a batch of 2
    cfg = small_cfg()
    d = NetData("lin", lin, {"sha256": "-"}, cfg, torch.device("cpu"), "test")
    x, y = d.t["train"]
    assert len(x) % cfg.batch_linear != 0

    def fresh():
        torch.manual_seed(0)
        m = SurrogateDragModel(cfg.hidden)
        m.set_normalisation("lin", **d.norm)
        return m, torch.optim.Adam(m.net("lin").parameters(), lr=1e-2)

    perms = [torch.randperm(len(x), generator=torch.Generator().manual_seed(e)) for e in range(3)]
    ref_model, ref_opt = fresh()
    ref_losses = []
    for perm in perms:
        tot = 0.0
        for i in range(0, len(x), cfg.batch_linear):
            idx = perm[i:i + cfg.batch_linear]
            loss = torch.nn.functional.mse_loss(ref_model.forward_net("lin", x[idx], normalised_output=True), y[idx])
            ref_opt.zero_grad()
            loss.backward()
            ref_opt.step()
            tot += float(loss.detach()) * len(idx)
        ref_losses.append(tot / len(x))

    model, opt = fresh()
    stepper = BatchStepper(model, opt, d, cuda_graph=True)  # no graph on the CPU
    losses = [stepper.epoch(p) for p in perms]
    np.testing.assert_allclose(losses, ref_losses, rtol=1e-5)
    for a, b in zip(model.lin_net.parameters(), ref_model.lin_net.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
