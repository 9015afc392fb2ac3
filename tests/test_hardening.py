"""The input boundary (docs/inputs.md): every case of the hardening review, each refused with an
InputError naming the place, or giving the right result; outputs checked before any work; no input
destroyed; no code run from a file."""

from __future__ import annotations

import hashlib
import os
import pathlib
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
import torch

import _coastdown_ref as ref
from corl_warp.assets import EXAMPLE_LOGS, REFERENCE_VEHICLE
from corl_warp.cli import main
from corl_warp.errors import InputError

MODEL = '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "inertia_box"\n'
CMDS = ["t"] + [f"cmd{j}" for j in range(6)]


def digest(path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


@pytest.fixture
def files(tmp_path):
    """A model, a command file, a velocity table, a wrench table and two logs, in tmp_path."""
    model = tmp_path / "m.toml"
    model.write_text(MODEL)
    cmds = tmp_path / "cmds.csv"
    pd.DataFrame([[0.0, 0.5, 0.5, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0]], columns=CMDS).to_csv(cmds, index=False)
    rng = np.random.default_rng(0)
    vel = tmp_path / "vel.csv"
    pd.DataFrame(rng.uniform(-1, 1, (20, 6)), columns=list("uvwpqr")).to_csv(vel, index=False)
    table = tmp_path / "table.csv"
    cols = ["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    pd.DataFrame(rng.uniform(-1, 1, (40, 12)), columns=cols).to_csv(table, index=False)
    log = tmp_path / "log.csv"
    log.write_bytes(EXAMPLE_LOGS[0].read_bytes())
    return {"model": model, "cmds": cmds, "vel": vel, "table": table, "log": log}


def run_cli(argv, capsys):
    """(exit status, stderr) of an in-process command; argparse errors give status 2."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


# -- 1. no code runs from a file ------------------------------------------------------------------
class _Payload:
    """Pickles as a call to Path.touch(marker): what a crafted checkpoint would run when unpickled."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def test_crafted_files_run_no_code_and_are_refused(tmp_path, capsys):
    from corl_warp.sdm.file import load_sdm
    from corl_warp.train.runner import read_checkpoint

    marker = tmp_path / "PAYLOAD_RAN"
    evil = tmp_path / "model_3.pt"
    torch.save({"actor_state_dict": _Payload(marker), "critic_state_dict": {}, "optimizer_state_dict": {},
                "iter": 3}, evil)
    for load in (read_checkpoint, load_sdm):
        with pytest.raises(InputError) as e:
            load(evil)
        assert str(evil) in str(e.value) and "refused" in str(e.value)
        assert "weights_only" not in str(e.value)  # no advice to load it unsafely
    rc, err = run_cli(["--device", "cpu", "train", "--resume", evil, "--out", tmp_path / "run", "--envs", "4"], capsys)
    assert rc == 1 and "refused" in err and str(evil) in err
    assert not marker.exists()
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_sdm_checkpoint_loader_refuses_objects(tmp_path):
    from corl_warp.sdm.train import _load_checkpoint

    marker = tmp_path / "PAYLOAD_RAN"
    ck = tmp_path / "sdm.pt.ckpt"
    torch.save({"version": 1, "x": _Payload(marker)}, ck)
    with pytest.raises(InputError, match="refused") as e:
        _load_checkpoint(ck, {}, {})
    assert "weights_only" not in str(e.value) and not marker.exists()


def test_torch_file_errors_name_the_file(tmp_path):
    from corl_warp.io.torchfile import load_tensors

    torch.save({"w": torch.ones(3)}, tmp_path / "ok.pt")
    assert torch.equal(load_tensors(tmp_path / "ok.pt")["w"], torch.ones(3))
    data = (tmp_path / "ok.pt").read_bytes()
    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    (tmp_path / "text.pt").write_text("hello")
    for name in ("trunc.pt", "text.pt", "missing.pt"):
        with pytest.raises(InputError, match=rf"{name}.*(not a readable|does not exist)"):
            load_tensors(tmp_path / name)


# -- 2. no command destroys its input -------------------------------------------------------------
@pytest.mark.parametrize("case", ["simulate-model", "simulate-commands", "wrench", "fit", "sysid", "sdm",
                                  "cfd", "compare", "drag-errors", "diagnose", "fit-sidecar"])
def test_out_naming_an_input_is_refused_and_the_input_kept(files, tmp_path, capsys, case):
    f = files
    m = f["model"]
    argv, victim = {
        "simulate-model": (["simulate", "--model", m, "--commands", f["cmds"], "--out", m], m),
        "simulate-commands": (["simulate", "--model", m, "--commands", f["cmds"], "--out", f["cmds"]], f["cmds"]),
        "wrench": (["wrench", "--model", m, "--table", f["vel"], "--out", f["vel"]], f["vel"]),
        "fit": (["fit", f["log"], "--model", m, "--free", "linear_drag", "--out", m], m),
        "fit-sidecar": (["fit", f["log"], "--model", tmp_path / "m.fit.json", "--free", "linear_drag", "--out", m],
                        None),
        "sysid": (["sysid", "coastdown", f["log"], "--out", f["log"]], f["log"]),
        "sdm": (["sdm", "train", "--linear", f["table"], "--angular", f["table"], "--out", f["table"]], f["table"]),
        "cfd": (["cfd", "sample", "--kind", "linear", "--n", "4", "--model", m, "--out", m], m),
        "compare": (["compare", f["log"], "--model", m, "--out", tmp_path], None),
        "drag-errors": (["drag-errors", "--table", f["table"], "--model", m, "--out", f["table"]], f["table"]),
        "diagnose": (["diagnose", f["log"], "--model", tmp_path / "model_plus_x.toml", "--out", tmp_path], None),
    }[case]
    if case == "fit-sidecar":  # the model is m.fit.json, which fit would write beside --out m.toml
        (tmp_path / "m.fit.json").write_text(MODEL)
        victim = tmp_path / "m.fit.json"
    if case == "compare":  # compare writes compare.json into --out: an input of that name is kept
        victim = tmp_path / "compare.json"
        victim.write_bytes(f["log"].read_bytes())
        argv[1] = victim
    if case == "diagnose":
        victim = tmp_path / "model_plus_x.toml"
        victim.write_text(MODEL)
    before = digest(victim)
    rc, err = run_cli(argv, capsys)
    assert rc == 1, err
    assert "input of this command" in err or "an input" in err, err
    assert digest(victim) == before


def test_train_refuses_out_holding_its_config_input(files, tmp_path, capsys):
    (tmp_path / "run").mkdir()
    cfg = tmp_path / "run" / "config.json"
    cfg.write_text(MODEL)
    rc, err = run_cli(["--device", "cpu", "train", "--model", cfg, "--out", tmp_path / "run"], capsys)
    assert rc == 1 and "config.json" in err and cfg.read_text() == MODEL


# -- 3. finite but huge values --------------------------------------------------------------------
def test_huge_model_parameter_is_refused(tmp_path):
    from corl_warp.model import load_model

    p = tmp_path / "m.toml"
    p.write_text('[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "linear_drag"\n'
                 'd = [1e300, 1, 1, 1, 1, 1]\n')
    with pytest.raises(InputError, match=rf"{p}, line 5: effect 'linear_drag': parameter 'd' must lie within"):
        load_model(p)
    p.write_text('[[effect]]\nname = "quadratic_drag"\nc = [1e12, 1, 1, 1, 1, 1]\n')  # at the bound: accepted
    assert load_model(p).effect("quadratic_drag").values["c"][0, 0] == 1e12


@pytest.mark.parametrize("column, value", [("u", 1e39), ("r", -2e3), ("Fx", 1e300)])
def test_huge_table_values_are_refused_by_wrench_and_drag_errors(files, tmp_path, capsys, column, value):
    t = pd.read_csv(files["table"])
    t.loc[3, column] = value
    t.to_csv(files["table"], index=False)
    out = tmp_path / "w.csv"
    if column != "Fx":  # (wrench reads only velocities and keeps the others)
        rc, err = run_cli(["wrench", "--model", files["model"], "--table", files["table"], "--out", out], capsys)
        assert rc == 1 and f"column '{column}', data row 4 (line 5)" in err and "physical bound" in err, err
        assert not out.exists()
    rc, err = run_cli(["drag-errors", "--table", files["table"], "--model", files["model"], "--out",
                       tmp_path / "de"], capsys)
    assert rc == 1 and f"column '{column}', data row 4 (line 5)" in err, err
    assert not (tmp_path / "de").exists()


def test_huge_log_values_are_refused(tmp_path):
    from corl_warp.io.logs import read_log

    df = pd.read_csv(EXAMPLE_LOGS[0], dtype={"trial": str})
    for col, value in (("u", 1e39), ("x", 1e8), ("t", 1e10)):
        bad = df.copy()
        bad.loc[5, col] = value
        bad.to_csv(tmp_path / "big.csv", index=False)
        with pytest.raises(InputError, match=rf"big\.csv: row 6, column '{col}'"):
            read_log(tmp_path / "big.csv")


# -- 4. simulate's duration ------------------------------------------------------------------------
@pytest.mark.parametrize("times, rows, t0, t1", [((5.0, 6.0), 51, 5.0, 6.0), ((-1.0, 2.0), 151, -1.0, 2.0)])
def test_simulate_spans_the_commands(files, tmp_path, capsys, times, rows, t0, t1):
    from corl_warp.io.logs import read_log

    cmds = tmp_path / "c.csv"
    pd.DataFrame([[times[0], 0.5, 0.5, 0, 0, 0, 0], [times[1], 0, 0, 0, 0, 0, 0]], columns=CMDS).to_csv(cmds,
                                                                                                      index=False)
    out = tmp_path / "log.csv"
    rc, err = run_cli(["simulate", "--model", files["model"], "--commands", cmds, "--out", out], capsys)
    assert rc == 0, err
    log = read_log(out)
    assert len(log) == rows and log.t.iloc[0] == pytest.approx(t0) and log.t.iloc[-1] == pytest.approx(t1)
    # the first command holds until the second one's time, the last one from then on
    held = log.t < times[1] - 1e-9
    assert (log.cmd0[held] == 0.5).all() and (log.cmd0[~held] == 0.0).all()


def test_simulate_refuses_commands_spanning_no_time(files, tmp_path, capsys):
    cmds = tmp_path / "c.csv"
    pd.DataFrame([[3.0, 0, 0, 0, 0, 0, 0]], columns=CMDS).to_csv(cmds, index=False)
    rc, err = run_cli(["simulate", "--model", files["model"], "--commands", cmds, "--out", tmp_path / "o.csv"],
                      capsys)
    assert rc == 1 and "spans no time" in err and str(cmds) in err
    rc, _ = run_cli(["simulate", "--model", files["model"], "--commands", cmds, "--out", tmp_path / "o.csv",
                     "--duration", "0.1"], capsys)
    assert rc == 0 and len(pd.read_csv(tmp_path / "o.csv")) == 6


# -- the weak ones ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["text", "random", "truncated", "folder"])
def test_a_vehicle_that_is_not_usd_is_an_input_error(tmp_path, capsys, kind):
    from corl_warp.vehicle import load_vehicle

    p = tmp_path / "v.usda"
    if kind == "text":
        p.write_text("hello, not USD\n")
    elif kind == "random":
        p.write_bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    elif kind == "truncated":
        p.write_bytes(REFERENCE_VEHICLE.read_bytes()[:20000])
    else:
        p.mkdir()
    with pytest.raises(InputError, match=rf"{p}"):
        load_vehicle(p)
    m = tmp_path / "m.toml"
    m.write_text(f'vehicle = "{p}"\n' + MODEL)
    rc, err = run_cli(["wrench", "--model", m, "--table", "assets/data/linear.parquet", "--out", tmp_path / "w.csv"],
                      capsys)
    assert rc == 1 and str(p) in err and "Traceback" not in err


def test_usd_truncated_names_the_line(tmp_path):
    from corl_warp.vehicle import load_vehicle

    p = tmp_path / "v.usda"
    p.write_bytes(REFERENCE_VEHICLE.read_bytes()[:20000])
    with pytest.raises(InputError, match=r"not a readable USD file \(parse error at line \d+"):
        load_vehicle(p)


def test_corrupt_bake_cache_is_rebuilt(tmp_path):
    from corl_warp.assets import REFERENCE_SDM
    from corl_warp.effects.sdm_baked import bake_sdm, baked_grids
    from corl_warp.sdm.weights import load_folded

    weights = tmp_path / "sdm.pt"
    weights.write_bytes(REFERENCE_SDM.read_bytes())
    folded, _ = load_folded(weights)
    cache = tmp_path / "sdm.pt.bake4.npz"
    want = bake_sdm(folded, 4)
    for junk in (b"garbage", b"PK\x03\x04 truncated zip"):
        cache.write_bytes(junk)
        lin, ang = baked_grids(folded, 4)
        np.testing.assert_array_equal(lin, want[0])
        np.testing.assert_array_equal(ang, want[1])
        with np.load(cache) as z:  # and the cache holds the rebuilt grids
            np.testing.assert_array_equal(z["lin"], want[0])


def test_empty_model_file_is_refused(tmp_path):
    from corl_warp.model import load_model

    for text in ("", "# nothing\n", f'vehicle = "{REFERENCE_VEHICLE}"\n'):
        (tmp_path / "m.toml").write_text(text)
        with pytest.raises(InputError, match=r"m\.toml: no \[\[effect\]\] table"):
            load_model(tmp_path / "m.toml")


def test_grid_must_be_a_whole_number(tmp_path):
    from corl_warp.model import load_model

    p = tmp_path / "m.toml"
    p.write_text('[[effect]]\nname = "sdm"\nweights = "assets/data/reference_sdm.pt"\nmode = "baked"\ngrid = 4.5\n')
    with pytest.raises(InputError, match=rf"{p}, line 5: effect 'sdm': parameter 'grid' must be a whole number"):
        load_model(p)
    p.write_text('[[effect]]\nname = "sdm"\nweights = "assets/data/reference_sdm.pt"\nmode = "baked"\ngrid = 8.0\n')
    assert load_model(p).effect("sdm").values["grid"][0] == 8


@pytest.mark.parametrize("argv_tail, option", [
    (["--dt", "0"], "--dt"), (["--dt", "nan"], "--dt"), (["--dt", "inf"], "--dt"), (["--duration", "-5"], "--duration"),
    (["--substeps", "2.5"], "--substeps"), (["--substeps", "0"], "--substeps"),
])
def test_bad_numbers_on_the_command_line(files, tmp_path, capsys, argv_tail, option):
    rc, err = run_cli(["simulate", "--model", files["model"], "--commands", files["cmds"], "--out",
                       tmp_path / "o.csv", *argv_tail], capsys)
    assert rc == 2 and f"argument {option}" in err and "Traceback" not in err, err
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("argv", [
    ["trials", "excitation", "--model", "{m}", "--out", "{d}", "--duration", "-5"],
    ["trials", "coastdown", "--model", "{m}", "--out", "{d}", "--dt", "nan"],
    ["compare", "{log}", "--model", "{m}", "--out", "{d}", "--dt", "0"],
    ["fit", "{log}", "--model", "{m}", "--free", "linear_drag", "--out", "{d}/f.toml", "--window", "-1"],
    ["cfd", "sample", "--kind", "linear", "--n", "2.5", "--out", "{d}/t.csv"],
    ["sdm", "train", "--linear", "{t}", "--angular", "{t}", "--out", "{d}/s.pt", "--epochs", "0"],
    ["view", "--manual", "--port", "70000"],
    ["evaluate", "--policy", "p.pt", "--episodes", "-3"],
    ["train", "--iterations", "nan"],
    ["train", "--envs", "4.5"],
    ["diagnose", "{log}", "--model", "{m}", "--out", "{d}", "--folds", "0"],
])
def test_bad_numbers_are_refused_by_every_command(files, tmp_path, capsys, argv):
    subs = {"{m}": str(files["model"]), "{d}": str(tmp_path / "o"), "{log}": str(files["log"]),
            "{t}": str(files["table"])}
    for k, v in subs.items():
        argv = [a.replace(k, v) for a in argv]
    rc, err = run_cli(argv, capsys)
    assert rc == 2 and "error: argument" in err, err
    assert not (tmp_path / "o").exists()


def test_train_config_numbers_are_checked(tmp_path, capsys):
    rc, err = run_cli(["--device", "cpu", "train", "--set", "ppo.gamma=nan", "--out", tmp_path / "r"], capsys)
    assert rc == 1 and "ppo.gamma must be a finite number" in err
    rc, err = run_cli(["--device", "cpu", "train", "--iterations", "0", "--out", tmp_path / "r"], capsys)
    assert rc == 1 and "iterations must be >= 1" in err
    assert not (tmp_path / "r").exists()


def _five_thruster_vehicle(tmp_path) -> pathlib.Path:
    text = REFERENCE_VEHICLE.read_text()
    a = text.index('        def Xform "front_right"')
    b = text.index("        }\n", a) + len("        }\n")
    p = tmp_path / "five.usda"
    p.write_text(text[:a] + text[b:])
    return p


def test_commands_for_missing_thrusters_are_refused_by_simulate(files, tmp_path, capsys):
    from corl_warp.vehicle import load_vehicle

    usd = _five_thruster_vehicle(tmp_path)
    assert load_vehicle(usd).num_thrusters == 5
    m = tmp_path / "five.toml"
    m.write_text(f'vehicle = "{usd}"\n' + MODEL)
    rc, err = run_cli(["simulate", "--model", m, "--commands", files["cmds"], "--out", tmp_path / "o.csv"], capsys)
    assert rc == 1 and "cmd5" in err and str(files["cmds"]) in err, err
    five = tmp_path / "c5.csv"
    pd.read_csv(files["cmds"]).drop(columns="cmd5").to_csv(five, index=False)
    rc, err = run_cli(["simulate", "--model", m, "--commands", five, "--out", tmp_path / "o.csv"], capsys)
    assert rc == 0, err
    assert [c for c in pd.read_csv(tmp_path / "o.csv").columns if c.startswith("cmd")] == [f"cmd{j}" for j in range(5)]


def test_stale_temp_files_of_killed_writes_are_removed(tmp_path):
    from corl_warp.io.atomic import atomic_write_text, temp_prefix

    target = tmp_path / "sdm.pt.ckpt"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"{temp_prefix(target)}{dead.pid}-abc.ckpt"
    stale.write_bytes(b"x" * 1000)
    alive = tmp_path / f"{temp_prefix(target)}{os.getpid()}-def.ckpt"  # a write in progress: kept
    alive.write_bytes(b"y")
    atomic_write_text(target, "done")
    assert target.read_text() == "done" and not stale.exists() and alive.exists()


def _tiny_tables(tmp_path):
    rng = np.random.default_rng(0)
    n = 60
    lin = pd.DataFrame(np.c_[rng.uniform(-1, 1, (n, 3)), np.zeros((n, 3)), rng.normal(size=(n, 6))],
                       columns=["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"])
    ang = pd.DataFrame(np.c_[np.zeros((n, 3)), rng.uniform(-1, 1, (n, 3)), rng.normal(size=(n, 6))],
                       columns=lin.columns)
    lin.to_csv(tmp_path / "lin.csv", index=False)
    ang.to_csv(tmp_path / "ang.csv", index=False)
    return tmp_path / "lin.csv", tmp_path / "ang.csv"


def test_sigterm_during_sdm_train_leaves_no_temp_file_and_resumes(tmp_path):
    """SIGTERM unwinds like Ctrl-C (status 130): the checkpoint is whole, no temporary file is left."""
    from corl_warp.sdm.train import checkpoint_path

    lin, ang = _tiny_tables(tmp_path)
    out = tmp_path / "sdm.pt"
    code = (f"import sys; from corl_warp.cli import main; sys.exit(main(['--device', 'cpu', 'sdm', 'train', "
            f"'--linear', r'{lin}', '--angular', r'{ang}', '--out', r'{out}', '--epochs', '100000', "
            f"'--hidden', '64', '64', '--no-progress']))")
    env = dict(os.environ, PYTHONPATH=str(pathlib.Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stderr=subprocess.PIPE, text=True)
    ckpt = checkpoint_path(out)
    deadline = time.time() + 240
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(1.0)
    proc.terminate()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name]
    assert torch.load(ckpt, weights_only=True)["epoch"] >= 1 and not out.exists()


def _fake_checkpoint(path, hidden):
    """A weights-only checkpoint whose actor has the given hidden width (17 observations, 6 actions)."""
    sd = {"mlp.0.weight": torch.zeros(hidden, 17), "mlp.0.bias": torch.zeros(hidden)}
    torch.save({"actor_state_dict": sd, "critic_state_dict": sd, "optimizer_state_dict": {}, "iter": 4}, path)


def test_resume_missing_or_mismatched_fails_before_writing(tmp_path, capsys):
    out = tmp_path / "run"
    rc, err = run_cli(["--device", "cpu", "train", "--resume", tmp_path / "nope.pt", "--out", out, "--envs", "4"],
                      capsys)
    assert rc == 1 and "nope.pt" in err and "does not exist" in err and not out.exists()
    _fake_checkpoint(tmp_path / "model_4.pt", hidden=7)
    rc, err = run_cli(["--device", "cpu", "train", "--resume", tmp_path / "model_4.pt", "--out", out, "--envs", "4",
                       "--hidden", "16", "16", "--no-export"], capsys)
    assert rc == 1 and "model_4.pt: the checkpoint does not fit" in err, err
    assert not out.exists()


def test_unwritable_output_is_refused_before_the_work(files, tmp_path, capsys, monkeypatch):
    import corl_warp.rollout
    import corl_warp.sdm.train

    def never(*a, **k):
        raise AssertionError("the computation started")

    monkeypatch.setattr(corl_warp.rollout, "simulate_commands", never)
    monkeypatch.setattr(corl_warp.sdm.train, "train_sdm", never)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    for argv in (["simulate", "--model", files["model"], "--commands", files["cmds"], "--out", blocker / "o.csv"],
                 ["sdm", "train", "--linear", files["table"], "--angular", files["table"], "--out", blocker / "s.pt"],
                 ["wrench", "--model", files["model"], "--table", files["vel"], "--out", blocker / "w.csv"],
                 ["simulate", "--model", files["model"], "--commands", files["cmds"], "--out", tmp_path],
                 ["drag-errors", "--table", files["table"], "--model", files["model"], "--out", blocker],
                 ["simulate", "--model", files["model"], "--commands", files["cmds"], "--out", tmp_path / "o.json"]):
        rc, err = run_cli(argv, capsys)
        assert rc == 1 and ("--out" in err or "unknown log format" in err), err
        assert "Traceback" not in err


def test_viewer_refuses_a_port_in_use(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, err = run_cli(["view", "--manual", "--port", port, "--duration", "0.1"], capsys)
    assert rc == 1 and f"port {port}" in err and "in use" in err


def test_coastdown_whose_speed_rises_is_refused():
    from corl_warp.sysid.coastdown import detect_coast

    df = ref.simulate_trial(0, +1, 0.8, np.random.default_rng(2), trial="u+0")
    driving = df[[f"cmd{k}" for k in range(6)]].abs().max(axis=1).to_numpy() > 0
    coast = df.index[int(np.flatnonzero(driving)[-1]) + 1:]  # the coasting run after the drive
    df.loc[coast, "u"] = np.linspace(0.3, 0.8, len(coast))  # the speed rises instead of decaying
    with pytest.raises(InputError, match=r"mem: trial 'u\+0': row \d+: the speed in column 'u' does not decay"):
        detect_coast(df, 0.08, source="mem")


def test_the_same_log_twice_is_refused(files, tmp_path, capsys):
    from corl_warp.sysid.coastdown import fit_coastdown
    from corl_warp.sysid.replay import load_trials

    copy = tmp_path / "copy.csv"
    copy.write_bytes(files["log"].read_bytes())
    for logs in ([files["log"], files["log"]], [files["log"], copy]):
        with pytest.raises(InputError, match="log '.*' (given twice|holds the same data)"):
            load_trials(logs)
        with pytest.raises(InputError, match="given twice|holds the same data"):
            fit_coastdown(logs)
    rc, err = run_cli(["compare", files["log"], files["log"], "--model", files["model"], "--out", tmp_path / "c"],
                      capsys)
    assert rc == 1 and "given twice" in err and not (tmp_path / "c").exists()


def test_interrupted_training_keeps_the_exported_policy(tmp_path):
    from corl_warp import model_from_effects
    from corl_warp.train.config import PoseEnvConfig, PPOConfig, PolicyConfig, TrainConfig
    from corl_warp.train.runner import train

    out = tmp_path / "run"
    (out / "exported").mkdir(parents=True)
    finished = b"the policy of a finished run"
    (out / "exported" / "policy.pt").write_bytes(finished)

    def interrupt(runner, rec):
        raise KeyboardInterrupt

    cfg = TrainConfig(env=PoseEnvConfig(num_envs=4), iterations=3, ppo=PPOConfig(num_steps_per_env=4),
                      policy=PolicyConfig(hidden_dims=(8,)), out=str(out), device="cpu", export=True)
    res = train(cfg, model=model_from_effects(["buoyancy", "inertia_box"]), print_fn=lambda *a, **k: None,
                on_iteration=interrupt)
    assert res.interrupted and res.exported == {} and res.checkpoint.exists()
    assert (out / "exported" / "policy.pt").read_bytes() == finished


# -- the boundary helpers --------------------------------------------------------------------------
def test_check_outputs(tmp_path):
    from corl_warp.io.outputs import check_outputs

    f = tmp_path / "in.csv"
    f.write_text("x")
    link = tmp_path / "link.csv"
    link.symlink_to(f)
    hard = tmp_path / "hard.csv"
    os.link(f, hard)
    for out in (f, link, hard):
        with pytest.raises(InputError, match="input of this command"):
            check_outputs(files={"--out": out}, inputs={"--table": f})
    with pytest.raises(InputError, match="is a folder"):
        check_outputs(files={"--out": tmp_path})
    with pytest.raises(InputError, match="is a file; a folder is meant"):
        check_outputs(dirs={"--out": (f, ["*.png"])})
    with pytest.raises(InputError, match=r"cannot be written: '.*in\.csv' is a file"):
        check_outputs(files={"--out": f / "sub" / "o.csv"})
    check_outputs(files={"--out": tmp_path / "new" / "deeper" / "o.csv"}, dirs={"--out": (tmp_path / "d", ["*"])},
                  inputs=[f])
    assert not (tmp_path / "new").exists() and not (tmp_path / "d").exists()  # checking writes nothing


def test_argparse_number_types():
    import argparse

    from corl_warp.io.validate import fraction, number, positive_float, positive_int

    assert positive_float("0.02") == 0.02 and positive_int("3") == 3 and positive_int("1e3") == 1000
    assert fraction("0") == 0.0 and number(int, none=True)("none") is None
    for parse, text in ((positive_float, "0"), (positive_float, "nan"), (positive_float, "-inf"), (positive_int, "4.5"),
                        (positive_int, "0"), (fraction, "1"), (positive_float, "x")):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


def test_log_csv_with_a_duplicate_column_is_refused(tmp_path):
    from corl_warp.io.logs import read_log

    df = pd.read_csv(EXAMPLE_LOGS[0], dtype={"trial": str})
    cols = list(df.columns)
    k = cols.index("u")
    dup = df.iloc[:, list(range(k + 1)) + [k] + list(range(k + 1, len(cols)))]
    dup.columns = cols[:k + 1] + ["u"] + cols[k + 1:]
    dup.to_csv(tmp_path / "dup.csv", index=False)
    with pytest.raises(InputError, match=r"dup\.csv: duplicate column name\(s\) in the header: 'u'"):
        read_log(tmp_path / "dup.csv")


# -- found by tests/test_fuzz_inputs.py ------------------------------------------------------------
@pytest.mark.parametrize("data, words", [
    (b"\n", "line 1 is empty"),  # was pandas.errors.EmptyDataError
    ("u,v,w,p,q,r,Fx,Fy,Fz,Mx,My,Mz\n".encode("utf-16"), "not a UTF-8 text file"),  # was UnicodeDecodeError
    (b"u,v,w,p,q,r\n1,2,3,4,5,6,7\n1,2,3,4,5,6\n", "line 2: 7 field"),  # pandas shifted such rows silently
    (b"u,v,w,p,q,r\n1,2,3,4,5,6\n1,2,3,4,5,6,7\n", "line 3: 7 field"),
])
def test_table_csv_that_is_not_a_table(tmp_path, data, words):
    from corl_warp.io.logs import read_log
    from corl_warp.io.tables import read_wrench_table

    (tmp_path / "t.csv").write_bytes(data)
    with pytest.raises(InputError, match=rf"t\.csv: .*{words}"):
        read_wrench_table(tmp_path / "t.csv", require_wrench=False)
    with pytest.raises(InputError, match=rf"t\.csv: .*{words}"):  # the same check for logs
        read_log(tmp_path / "t.csv")


def test_usd_whose_error_quotes_non_utf8_bytes(tmp_path):
    from corl_warp.vehicle import load_vehicle

    p = tmp_path / "v.usda"  # USD's error message quotes the bad bytes; str() of it failed
    p.write_bytes(b"#usda\x80 1.0\n" + REFERENCE_VEHICLE.read_bytes()[11:])
    with pytest.raises(InputError, match=r"v\.usda: not a readable USD file"):
        load_vehicle(p)


def test_per_world_rows_not_matching_the_worlds_name_the_model_line(tmp_path):
    from corl_warp.model import load_model
    from corl_warp.simulator import Simulator

    p = tmp_path / "m.toml"
    p.write_text('[[effect]]\nname = "buoyancy"\nvolume = [0.025, 0.026]\n')  # two worlds' volumes
    model = load_model(p)
    Simulator(model, num_worlds=2, device="cpu", check_every=0)  # one per world: fine
    with pytest.raises(InputError, match=rf"{p}, line 2: effect 'buoyancy': parameter 'volume' has 2 rows"):
        Simulator(model, num_worlds=3, device="cpu", check_every=0)
