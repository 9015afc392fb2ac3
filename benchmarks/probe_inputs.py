"""Probe every subcommand as a careful user and as an adversary would (docs/inputs.md).

Each probe runs one ``corl-warp`` command (in process through ``corl_warp.cli.main``, or as a
subprocess where a signal is sent) on files made here, and is classified as

- **clear error**: the command refused (status 1, or 2 for a bad option) with a one-line message
  that names the place (file, option, row, column, field), left no output and no temporary file,
  and changed no input;
- **correct result**: status 0 and the output checked against what it must be;
- **wrong result**: status 0 where an error was due, a wrong output, a changed input, a partial
  or temporary file left, or an error that does not name the place;
- **traceback**: a Python exception escaped the command.

    python benchmarks/probe_inputs.py [--only SUBSTRING] [--json OUT.json]

prints one line per probe and the four counts; exit status 1 if any probe is wrong or a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CMDS = ["t"] + [f"cmd{j}" for j in range(6)]
TABLE = ["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
BOX = '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "inertia_box"\n'
LINEAR = '[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "linear_drag"\nd = [18.0, 30.0, 60.0, 1.0, 2.0, 2.0]\n'


@dataclass
class Probe:
    name: str
    argv: list | Callable  # list of str (placeholders {w} workspace, {o} this probe's output folder) or fn(w, o)
    expect: str = "error"  # "error" or "ok"
    words: tuple = ()  # an error must contain these (the place it names)
    check: Callable | None = None  # ok: check(w, o, stdout) -> str ("" when right, else what is wrong)
    outputs: tuple = ()  # paths (placeholders) that must not exist after an error
    subprocess: bool = False  # argv is fn(w, o) -> (rc, stderr) run by itself
    setup: Callable | None = None  # setup(w, o) before the command


@dataclass
class Outcome:
    probe: str
    verdict: str
    detail: str = ""


# -- the workspace ------------------------------------------------------------------------------------
def make_workspace(w: Path) -> None:
    from corl_warp.assets import EXAMPLE_LOGS, REFERENCE_SDM, REFERENCE_VEHICLE
    from corl_warp.sysid.coastdown import AXES

    rng = np.random.default_rng(0)
    (w / "box.toml").write_text(BOX)
    (w / "linear.toml").write_text(LINEAR)
    (w / "empty.toml").write_text("")
    (w / "notoml.toml").write_text("this is [[ not toml\n")
    (w / "unknown.toml").write_text('[[effect]]\nname = "warp_drive"\n')
    (w / "huge.toml").write_text('[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "quadratic_drag"\n'
                                 'c = [1e300, 1, 1, 1, 1, 1]\n')
    (w / "huge39.toml").write_text('[[effect]]\nname = "buoyancy"\n[[effect]]\nname = "linear_drag"\n'
                                   'd = [1e39, 1, 1, 1, 1, 1]\n')
    (w / "grid.toml").write_text('[[effect]]\nname = "sdm"\nweights = "sdm.pt"\nmode = "baked"\ngrid = 4.5\n')
    (w / "baked.toml").write_text('[[effect]]\nname = "sdm"\nweights = "sdm.pt"\nmode = "baked"\ngrid = 8\n')
    (w / "evil_sdm.toml").write_text('[[effect]]\nname = "sdm"\nweights = "evil.pt"\n')
    shutil.copy(REFERENCE_SDM, w / "sdm.pt")
    text = REFERENCE_VEHICLE.read_text()
    (w / "auv.usda").write_text(text)
    a = text.index('        def Xform "front_right"')
    b = text.index("        }\n", a) + len("        }\n")
    (w / "five.usda").write_text(text[:a] + text[b:])
    (w / "five.toml").write_text('vehicle = "five.usda"\n' + BOX)
    (w / "text.usda").write_text("not a USD file\n")
    (w / "random.usda").write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    (w / "trunc.usda").write_bytes(REFERENCE_VEHICLE.read_bytes()[:20000])
    for k in ("text", "random", "trunc"):
        (w / f"veh_{k}.toml").write_text(f'vehicle = "{k}.usda"\n' + BOX)
    # commands
    def cmds(name, rows, cols=CMDS):
        pd.DataFrame(rows, columns=cols).to_csv(w / name, index=False)

    cmds("cmds.csv", [[0.0, 0.5, 0.5, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_5_6.csv", [[5.0, 0.5, 0.5, 0, 0, 0, 0], [6.0, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_m1_2.csv", [[-1.0, 0.5, 0.5, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_big.csv", [[0.0, 1.5, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_nan.csv", [[0.0, np.nan, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_back.csv", [[0.0, 0, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0, 0]])
    cmds("cmds_no5.csv", [[0.0, 0.5, 0.5, 0, 0, 0], [1.0, 0, 0, 0, 0, 0]], CMDS[:6])
    cmds("cmds_6.csv", [[0.0, 0.5, 0.5, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0, 0]], CMDS + ["cmd6"])
    cmds("cmds_one.csv", [[0.0, 0.5, 0.5, 0, 0, 0, 0]])
    cmds("cmds_time.csv", [[0.0, 0, 0, 0, 0, 0, 0], [1e12, 0, 0, 0, 0, 0, 0]])
    (w / "cmds_dup.csv").write_text("t,cmd0,cmd0,cmd1,cmd2,cmd3,cmd4,cmd5\n0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0\n")
    (w / "cmds_empty.csv").write_text("")
    # tables
    nu = np.round(rng.uniform(-1, 1, (40, 6)), 6)
    pd.DataFrame(nu[:20], columns=TABLE[:6]).to_csv(w / "vel.csv", index=False)
    tab = pd.DataFrame(np.c_[nu, np.round(rng.uniform(-5, 5, (40, 6)), 6)], columns=TABLE)
    tab.to_csv(w / "table.csv", index=False)
    for name, col, value in (("vel_1e39.csv", "u", 1e39), ("vel_nan.csv", "v", np.nan)):
        v = pd.DataFrame(nu[:20], columns=TABLE[:6])
        v.loc[3, col] = value
        v.to_csv(w / name, index=False)
    for name, col, value in (("table_1e39.csv", "u", 1e39), ("table_F1e300.csv", "Fx", 1e300)):
        t = tab.copy()
        t.loc[3, col] = value
        t.to_csv(w / name, index=False)
    pd.DataFrame(nu[:20, :5], columns=TABLE[:5]).to_csv(w / "vel_missing.csv", index=False)
    (w / "vel_utf16.csv").write_bytes((w / "vel.csv").read_text().encode("utf-16"))
    (w / "vel_semicolon.csv").write_text((w / "vel.csv").read_text().replace(",", ";"))
    (w / "vel_dup.csv").write_text((w / "vel.csv").read_text().replace("u,v,w", "u,u,w", 1))
    lin = pd.DataFrame(np.c_[nu[:, :3], np.zeros((40, 3)), rng.normal(size=(40, 6))], columns=TABLE)
    ang = pd.DataFrame(np.c_[np.zeros((40, 3)), nu[:, 3:], rng.normal(size=(40, 6))], columns=TABLE)
    lin.to_csv(w / "lin.csv", index=False)
    ang.to_csv(w / "ang.csv", index=False)
    # logs: the example log, a coast-down set made with the simulator, a rising "coast-down"
    shutil.copy(EXAMPLE_LOGS[0], w / "steps.csv")
    shutil.copy(EXAMPLE_LOGS[1], w / "multisine.csv")
    shutil.copy(w / "steps.csv", w / "steps_copy.csv")
    big = pd.read_csv(w / "steps.csv", dtype={"trial": str})
    big.loc[10, "u"] = 1e39
    big.to_csv(w / "steps_1e39.csv", index=False)
    from corl_warp.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        main(["--device", "cpu", "trials", "coastdown", "--model", str(w / "linear.toml"), "--axes", "u",
              "--n-per-direction", "2", "--drive", "3", "--coast", "6", "--noise", "none", "--out",
              str(w / "coast")])
    up = pd.read_csv(w / "coast" / "coastdown_u_pos.csv", dtype={"trial": str})
    cmd_cols = [c for c in up.columns if c.startswith("cmd")]
    for tid, g in up.groupby("trial", sort=False):
        coasting = g.index[(g[cmd_cols].abs().max(axis=1) == 0).to_numpy() & (g.index > g.index[0] + 5)]
        up.loc[coasting, "u"] = np.linspace(0.2, 0.6, len(coasting))  # speeds that rise while "coasting"
    up.to_csv(w / "rising.csv", index=False)
    # torch files: a crafted checkpoint, a mismatched one, policies
    import torch

    class Payload:
        def __reduce__(self):
            return (pathlib.Path.touch, (w / "PAYLOAD_RAN",))

    torch.save({"actor_state_dict": Payload(), "critic_state_dict": {}, "optimizer_state_dict": {}, "iter": 3},
               w / "evil.pt")
    sd = {"mlp.0.weight": torch.zeros(7, 17), "mlp.0.bias": torch.zeros(7)}
    torch.save({"actor_state_dict": sd, "critic_state_dict": sd, "optimizer_state_dict": {}, "iter": 4},
               w / "model_4.pt")

    class Zero(torch.nn.Module):
        def forward(self, obs):
            return 0.0 * obs[:, :6]

    class Wrong(torch.nn.Module):
        def forward(self, obs):
            return obs[:, :4]

    torch.jit.script(Zero()).save(str(w / "policy.pt"))
    torch.jit.script(Wrong()).save(str(w / "wrong_policy.pt"))
    (w / "afile").write_text("a regular file where a folder is needed\n")
    (w / "diag").mkdir()
    (w / "diag" / "model_plus_quadratic_drag.toml").write_text(LINEAR)
    _ = AXES


# -- checks of results ----------------------------------------------------------------------------------
def _log_check(rows, t0, t1, first_cmd=0.5):
    def check(w, o, out):
        from corl_warp.io.logs import read_log

        log = read_log(o / "log.csv")
        if len(log) != rows or abs(log.t.iloc[0] - t0) > 1e-9 or abs(log.t.iloc[-1] - t1) > 1e-9:
            return f"{len(log)} rows, t = {log.t.iloc[0]}..{log.t.iloc[-1]} (want {rows}, {t0}..{t1})"
        if log.cmd0.iloc[0] != first_cmd:
            return f"cmd0 at the start is {log.cmd0.iloc[0]}"
        return ""
    return check


def _finite_table(path, rows=None):
    def check(w, o, out):
        df = pd.read_csv(str(path).format(w=w, o=o)) if str(path).endswith(".csv") else pd.read_parquet(
            str(path).format(w=w, o=o))
        num = df.select_dtypes("number").to_numpy(np.float64)
        if not np.isfinite(num).all():
            return "non-finite values in the output"
        if rows is not None and len(df) != rows:
            return f"{len(df)} rows, want {rows}"
        return ""
    return check


def _wrench_check(w, o, out):
    """The box model's wrench (inertia_box; buoyancy is hydrostatic) against the numpy reference."""
    sys.path.insert(0, str(ROOT / "tests"))
    import reference as ref

    from corl_warp.assets import REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    v = load_vehicle(REFERENCE_VEHICLE)
    got = pd.read_csv(o / "w.csv")
    nu = got[TABLE[:6]].to_numpy()
    want = np.array([ref.inertia_box(n, v.mass, np.diag(v.inertia), v.water_density, v.water_viscosity) for n in nu])
    err = np.abs(got[TABLE[6:]].to_numpy() - want).max()
    return "" if err < 1e-3 else f"wrench differs from the reference by {err:g}"


def _baked_check(w, o, out):
    """A corrupt bake cache gives the same wrench as a clean one (it is rebuilt)."""
    from corl_warp.cli import main

    clean = o / "clean"
    clean.mkdir()
    shutil.copy(w / "sdm.pt", clean / "sdm.pt")
    shutil.copy(w / "baked.toml", clean / "baked.toml")
    with contextlib.redirect_stdout(io.StringIO()):
        main(["--device", "cpu", "wrench", "--model", str(clean / "baked.toml"), "--table", str(w / "vel.csv"),
              "--out", str(clean / "w.csv")])
    a, b = pd.read_csv(o / "w.csv"), pd.read_csv(clean / "w.csv")
    if not np.allclose(a[TABLE[6:]].to_numpy(), b[TABLE[6:]].to_numpy()):
        return "the wrench with the corrupt cache differs from a clean run"
    with np.load(w / "sdm.pt.bake8.npz") as z:  # and the cache was rebuilt
        return "" if z["lin"].shape == (512, 6) else "cache not rebuilt"


def _corrupt_cache(w, o):
    (w / "sdm.pt.bake8.npz").write_bytes(b"PK\x03\x04 not a zip any more")


def _sdm_check(w, o, out):
    from corl_warp.sdm.file import load_sdm

    load_sdm(o / "s.pt")
    return "" if not list(o.glob(".*tmp-*")) else "temporary files left"


def _model_check(path):
    def check(w, o, out):
        from corl_warp.model import load_model

        m = load_model(o / path)
        for e in m.effects:
            for k, v in e.values.items():
                if e.param(k).kind == "float" and not np.isfinite(v).all():
                    return f"{e.name}.{k} not finite"
        return ""
    return check


def _json_check(path):
    """Every number in the JSON output finite (json writes NaN and Infinity, which are not JSON)."""
    def check(w, o, out):
        text = (o / path).read_text()
        bad = [t for t in ("NaN", "Infinity") if t in text]
        return "" if not bad else f"{path} holds {bad}"
    return check


# -- probes run as subprocesses (signals) ------------------------------------------------------------------------
def _python(code: str, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", code], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _sdm_code(w, o, epochs=100000):
    return (f"import sys; from corl_warp.cli import main; sys.exit(main(['--device', 'cpu', 'sdm', 'train', "
            f"'--linear', r'{w}/lin.csv', '--angular', r'{w}/ang.csv', '--out', r'{o}/s.pt', '--epochs', "
            f"'{epochs}', '--hidden', '256', '256', '--no-progress']))")


def _wait_for(path: Path, proc, timeout=300.0):
    t = time.time() + timeout
    while not path.exists() and proc.poll() is None and time.time() < t:
        time.sleep(0.1)


def _sigterm_sdm(w, o):
    proc = _python(_sdm_code(w, o), o)
    _wait_for(o / "s.pt.ckpt", proc)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    temps = [p.name for p in o.iterdir() if ".tmp-" in p.name]
    problem = "" if not temps else f"temporary files left: {temps}"
    return proc.returncode, err, problem


def _sigkill_sdm(w, o):
    """SIGKILL during training; a kill inside a checkpoint write leaves ``.s.pt.ckpt.tmp-<pid>-*`` (planted
    here, as the timing of a real one cannot be chosen): the next run removes it."""
    proc = _python(_sdm_code(w, o), o)
    _wait_for(o / "s.pt.ckpt", proc)
    time.sleep(0.3)
    proc.kill()
    proc.wait()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (o / f".s.pt.ckpt.tmp-{dead.pid}-x.ckpt").write_bytes(b"\0" * 25_000_000)
    rerun = _python(_sdm_code(w, o, epochs=2).replace("'--no-progress'", "'--no-progress', '--fresh'"), o)
    _, err = rerun.communicate(timeout=300)
    temps = [p.name for p in o.iterdir() if ".tmp-" in p.name]
    return rerun.returncode, err, ("" if not temps else f"temporary files left after the rerun: {temps}")


def _sigterm_train(w, o):
    exported = o / "run" / "exported"
    exported.mkdir(parents=True)
    (exported / "policy.pt").write_bytes(b"the policy of a finished run")
    code = ("import sys; from corl_warp.cli import main; sys.exit(main(['--device', 'cpu', 'train', '--envs', '4', "
            f"'--iterations', '100000', '--steps-per-env', '4', '--hidden', '8', '--out', r'{o}/run', "
            "'--threads', '1']))")
    proc = _python(code, o)
    _wait_for(o / "run" / "config.json", proc)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=180)
    err = out + err  # (train reports the interruption on stdout)
    kept = (exported / "policy.pt").read_bytes() == b"the policy of a finished run"
    ckpts = list((o / "run").glob("model_*.pt"))
    problem = "" if kept and ckpts else ("exported/policy.pt replaced" if not kept else "no checkpoint saved")
    return proc.returncode, err, problem


def _port_in_use(w, o):
    from corl_warp.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        return main(["view", "--manual", "--port", str(port), "--duration", "0.2"]), port


# -- the probes --------------------------------------------------------------------------------------------
def probes() -> list[Probe]:
    S = ["simulate", "--model", "{w}/box.toml", "--commands", "{w}/cmds.csv", "--out", "{o}/log.csv"]
    W = ["wrench", "--model", "{w}/box.toml", "--table", "{w}/vel.csv", "--out", "{o}/w.csv"]
    D = ["drag-errors", "--table", "{w}/table.csv", "--model", "{w}/box.toml", "--out", "{o}/de"]
    C = ["cfd", "sample", "--kind", "linear", "--n", "8", "--model", "{w}/box.toml", "--out", "{o}/t.csv"]
    T = ["sdm", "train", "--linear", "{w}/lin.csv", "--angular", "{w}/ang.csv", "--out", "{o}/s.pt", "--epochs", "2",
         "--hidden", "8", "--no-progress"]
    F = ["fit", "{w}/steps.csv", "--model", "{w}/linear.toml", "--free", "linear_drag", "--out", "{o}/f.toml"]
    Y = ["sysid", "coastdown", "{w}/coast/coastdown_u_pos.csv", "{w}/coast/coastdown_u_neg.csv", "--fill", "10",
         "--out", "{o}/c.toml"]
    K = ["compare", "{w}/steps.csv", "--model", "{w}/linear.toml", "--horizon", "0.5", "--out", "{o}/cmp"]
    G = ["diagnose", "{w}/steps.csv", "--model", "{w}/linear.toml", "--out", "{o}/dg"]
    R = ["trials", "excitation", "--model", "{w}/box.toml", "--n-trials", "1", "--duration", "1", "--out", "{o}/tr"]
    TR = ["train", "--envs", "4", "--iterations", "1", "--steps-per-env", "4", "--hidden", "8", "--out", "{o}/run",
          "--no-export"]
    E = ["evaluate", "--policy", "{w}/policy.pt", "--model", "{w}/box.toml", "--episodes", "2", "--out", "{o}/e.json"]
    V = ["view", "--manual", "--port", "0", "--duration", "0.2"]

    def sub(base, **repl):
        out = list(base)
        for k, v in repl.items():
            flag = "--" + k.replace("_", "-")
            if flag in out:
                out[out.index(flag) + 1] = v
            else:
                out += [flag, v]
        return out

    P = []
    add = P.append
    # --- simulate (issue item 4 and the weak numbers)
    add(Probe("simulate: commands at t = 5, 6", sub(S, commands="{w}/cmds_5_6.csv"), "ok", check=_log_check(51, 5, 6)))
    add(Probe("simulate: commands at t = -1, 2", sub(S, commands="{w}/cmds_m1_2.csv"), "ok",
              check=_log_check(151, -1, 2)))
    add(Probe("simulate: plain run", S, "ok", check=_log_check(51, 0, 1)))
    for opt, val in (("dt", "0"), ("dt", "nan"), ("dt", "-1"), ("dt", "inf"), ("duration", "-5"), ("duration", "nan"),
                     ("substeps", "0"), ("substeps", "2.5")):
        add(Probe(f"simulate --{opt} {val}", sub(S, **{opt: val}), words=(f"--{opt}",), outputs=("{o}/log.csv",)))
    add(Probe("simulate --duration 1e12 (too many steps)", sub(S, duration="1e12"), words=("steps",),
              outputs=("{o}/log.csv",)))
    add(Probe("simulate --out = its model", sub(S, out="{w}/box.toml"), words=("--out", "input")))
    add(Probe("simulate --out = its commands", sub(S, out="{w}/cmds.csv"), words=("--out", "input")))
    add(Probe("simulate --out a folder", sub(S, out="{w}"), words=("--out", "folder")))
    add(Probe("simulate --out under a file", sub(S, out="{w}/afile/log.csv"), words=("--out", "afile")))
    add(Probe("simulate --out .json", sub(S, out="{o}/log.json"), words=("log.json", "format")))
    for f, words in (("cmds_big.csv", ("row 1", "cmd0")), ("cmds_nan.csv", ("row 1", "cmd0")),
                     ("cmds_back.csv", ("row 3", "'t'")), ("cmds_no5.csv", ("cmd5",)), ("cmds_6.csv", ("cmd6",)),
                     ("cmds_dup.csv", ("cmd0",)), ("cmds_empty.csv", ("cmds_empty.csv",)),
                     ("cmds_one.csv", ("spans no time",)), ("cmds_time.csv", ("row 2", "'t'")),
                     ("missing.csv", ("missing.csv",))):
        add(Probe(f"simulate --commands {f}", sub(S, commands="{w}/" + f), words=(f,) + words,
                  outputs=("{o}/log.csv",)))
    add(Probe("simulate: 5-thruster vehicle, commands with cmd5", sub(S, model="{w}/five.toml"), words=("cmd5",)))
    add(Probe("simulate: 5-thruster vehicle, cmd0..cmd4", sub(S, model="{w}/five.toml", commands="{w}/cmds_no5.csv"),
              "ok", check=_log_check(51, 0, 1)))
    for m, words in (("missing.toml", ("missing.toml",)), ("empty.toml", ("empty.toml", "[[effect]]")),
                     ("notoml.toml", ("notoml.toml", "TOML")), ("unknown.toml", ("unknown.toml", "warp_drive")),
                     ("huge.toml", ("huge.toml", "line 5", "'c'")), ("huge39.toml", ("huge39.toml", "'d'")),
                     ("grid.toml", ("grid.toml", "line 5", "'grid'")), ("veh_text.toml", ("text.usda",)),
                     ("veh_random.toml", ("random.usda",)), ("veh_trunc.toml", ("trunc.usda", "line"))):
        add(Probe(f"simulate --model {m}", sub(S, model="{w}/" + m), words=words, outputs=("{o}/log.csv",)))
    # --- wrench (issue items 2 and 3)
    add(Probe("wrench: box model against the numpy reference", W, "ok", check=_wrench_check))
    add(Probe("wrench --table X --out X", sub(W, out="{w}/vel.csv"), words=("--out", "input")))
    for f, words in (("vel_1e39.csv", ("'u'", "row 4")), ("vel_nan.csv", ("'v'", "row 4")),
                     ("vel_missing.csv", ("'r'",)), ("vel_utf16.csv", ("UTF-8",)), ("vel_semicolon.csv", ("missing",)),
                     ("vel_dup.csv", ("'u'",))):
        add(Probe(f"wrench --table {f}", sub(W, table="{w}/" + f), words=(f,) + words, outputs=("{o}/w.csv",)))
    add(Probe("wrench --model huge.toml (1e300)", sub(W, model="{w}/huge.toml"), words=("huge.toml", "'c'"),
              outputs=("{o}/w.csv",)))
    add(Probe("wrench --out under a file", sub(W, out="{w}/afile/w.csv"), words=("--out", "afile")))
    add(Probe("wrench: baked SDM with a corrupt bake cache", sub(W, model="{w}/baked.toml"), "ok", check=_baked_check,
              setup=_corrupt_cache))
    add(Probe("wrench --model evil_sdm.toml (crafted SDM file)", sub(W, model="{w}/evil_sdm.toml"),
              words=("evil.pt", "refused")))
    # --- drag-errors
    add(Probe("drag-errors: plain run", D, "ok", check=_finite_table("{o}/de/drag_errors.csv")))
    add(Probe("drag-errors --table with u = 1e39", sub(D, table="{w}/table_1e39.csv"), words=("'u'", "row 4"),
              outputs=("{o}/de",)))
    add(Probe("drag-errors --table with Fx = 1e300", sub(D, table="{w}/table_F1e300.csv"), words=("'Fx'", "row 4"),
              outputs=("{o}/de",)))
    add(Probe("drag-errors --model huge.toml", sub(D, model="{w}/huge.toml"), words=("huge.toml",),
              outputs=("{o}/de",)))
    add(Probe("drag-errors --out = its table", sub(D, out="{w}/table.csv"), words=("--out", "input")))
    add(Probe("drag-errors --out a file", sub(D, out="{w}/afile"), words=("--out", "folder")))
    # --- cfd sample
    add(Probe("cfd sample: 8 linear rows", C, "ok", check=_finite_table("{o}/t.csv", rows=8)))
    for opt, val in (("n", "0"), ("n", "2.5"), ("max_lin", "nan"), ("max_lin", "1e39"), ("chunk", "0"), ("seed", "-1")):
        add(Probe(f"cfd sample --{opt.replace('_', '-')} {val}", sub(C, **{opt: val}),
                  words=(f"--{opt.replace('_', '-')}",), outputs=("{o}/t.csv",)))
    add(Probe("cfd sample --out = its model", sub(C, out="{w}/box.toml"), words=("--out", "input")))
    add(Probe("cfd sample --out .txt", sub(C, out="{o}/t.txt"), words=("t.txt", "format")))
    add(Probe("cfd sample: a corrupt partial file", C, "ok", check=_finite_table("{o}/t.csv", rows=8),
              setup=lambda w, o: (o / "t.csv.partial.npz").write_bytes(b"garbage")))
    # --- sdm train (items 1 and 2; the temp file)
    add(Probe("sdm train: tiny run", T, "ok", check=_sdm_check))
    add(Probe("sdm train --out = its linear table", sub(T, out="{w}/lin.csv"), words=("--out", "input")))
    for k in ("text", "random", "trunc"):
        add(Probe(f"sdm train --vehicle {k}.usda", sub(T, vehicle="{w}/" + k + ".usda"), words=(f"{k}.usda", "USD"),
                  outputs=("{o}/s.pt",)))
    for opt, val in (("epochs", "0"), ("lr_linear", "nan"), ("val_fraction", "1.5"), ("hidden", "0"),
                     ("batch_linear", "-1")):
        add(Probe(f"sdm train --{opt.replace('_', '-')} {val}", sub(T, **{opt: val}),
                  words=(f"--{opt.replace('_', '-')}",), outputs=("{o}/s.pt",)))
    add(Probe("sdm train --linear with u = 1e39", sub(T, linear="{w}/table_1e39.csv"), words=("'u'",),
              outputs=("{o}/s.pt",)))
    add(Probe("sdm train --out under a file", sub(T, out="{w}/afile/s.pt"), words=("--out", "afile")))
    add(Probe("sdm train: a corrupt checkpoint", T, words=("s.pt.ckpt", "--fresh"),
              setup=lambda w, o: (o / "s.pt.ckpt").write_bytes(b"garbage")))
    add(Probe("sdm train: SIGTERM during training", _sigterm_sdm, subprocess=True, expect="interrupt"))
    add(Probe("sdm train: SIGKILL during training, then rerun", _sigkill_sdm, subprocess=True, expect="ok"))
    # --- fit
    add(Probe("fit: linear_drag on the example log", F, "ok", check=_model_check("f.toml")))
    add(Probe("fit --out = its model", sub(F, out="{w}/linear.toml"), words=("--out", "input")))
    add(Probe("fit --out = its log", sub(F, out="{w}/steps.csv"), words=("--out", "input")))
    add(Probe("fit: the same log twice", F[:2] + ["{w}/steps.csv"] + F[2:], words=("steps.csv", "twice")))
    add(Probe("fit: a log and its copy", F[:2] + ["{w}/steps_copy.csv"] + F[2:], words=("same data",)))
    add(Probe("fit: a log with u = 1e39", ["fit", "{w}/steps_1e39.csv"] + F[2:], words=("steps_1e39.csv", "'u'")))
    for opt, val in (("window", "-1"), ("dt", "0"), ("max_gap", "nan"), ("substeps", "0")):
        add(Probe(f"fit --{opt.replace('_', '-')} {val}", sub(F, **{opt: val}), words=(f"--{opt.replace('_', '-')}",)))
    # --- sysid coastdown
    add(Probe("sysid coastdown: simulated surge trials", Y, "ok", check=_model_check("c.toml")))
    add(Probe("sysid coastdown --out = a log", sub(Y, out="{w}/coast/coastdown_u_pos.csv"), words=("--out", "input")))
    add(Probe("sysid coastdown: the same log twice", Y[:3] + ["{w}/coast/coastdown_u_pos.csv"] + Y[4:],
              words=("twice",)))
    add(Probe("sysid coastdown: a coast-down whose speed rises", ["sysid", "coastdown", "{w}/rising.csv", "--fill", "10",
                                                                   "--out", "{o}/c.toml"],
              words=("rising.csv", "does not decay")))
    add(Probe("sysid coastdown --vehicle text.usda", sub(Y, vehicle="{w}/text.usda"), words=("text.usda",)))
    for opt, val in (("dead_band", "nan"), ("fill", "-1"), ("added_mass", "nan,0,0,0,0,0"), ("max_gap", "0")):
        add(Probe(f"sysid coastdown --{opt.replace('_', '-')} {val}", sub(Y, **{opt: val}),
                  words=(f"--{opt.replace('_', '-')}",)))
    # --- compare and diagnose
    add(Probe("compare: the linear model on the example log", K, "ok",
              check=_json_check("cmp/compare.json")))
    add(Probe("compare: the same log twice", K[:2] + ["{w}/steps.csv"] + K[2:], words=("twice",)))
    add(Probe("compare --out = its log", sub(K, out="{w}/steps.csv"), words=("--out", "input")))
    add(Probe("compare --dt 0", sub(K, dt="0"), words=("--dt",)))
    add(Probe("compare --model huge39.toml", sub(K, model="{w}/huge39.toml"), words=("huge39.toml",)))
    add(Probe("diagnose --folds 0", sub(G, folds="0"), words=("--folds",)))
    add(Probe("diagnose --out holding its model (model_plus_quadratic_drag.toml)",
              sub(G, model="{w}/diag/model_plus_quadratic_drag.toml", out="{w}/diag"), words=("--out", "input")))
    add(Probe("diagnose: logs and --table", G + ["--table", "{w}/table.csv"], words=("--table",)))
    add(Probe("diagnose: the same log twice", G[:2] + ["{w}/steps.csv"] + G[2:], words=("twice",)))
    # --- trials
    add(Probe("trials excitation: one trial of 1 s", R, "ok", check=_finite_table("{o}/tr/excitation.csv", rows=51)))
    for opt, val in (("duration", "-5"), ("dt", "nan"), ("n_trials", "0"), ("substeps", "1.5")):
        add(Probe(f"trials excitation --{opt.replace('_', '-')} {val}", sub(R, **{opt: val}),
                  words=(f"--{opt.replace('_', '-')}",)))
    add(Probe("trials --out a file", sub(R, out="{w}/afile"), words=("--out", "folder")))
    # --- train (items 1 and the resume)
    add(Probe("train --resume a crafted checkpoint", sub(TR, resume="{w}/evil.pt"), words=("evil.pt", "refused"),
              outputs=("{o}/run", "{w}/PAYLOAD_RAN")))
    add(Probe("train --resume a missing checkpoint", sub(TR, resume="{w}/nope.pt"), words=("nope.pt",),
              outputs=("{o}/run",)))
    add(Probe("train --resume a mismatched checkpoint", sub(TR, resume="{w}/model_4.pt"),
              words=("model_4.pt", "does not fit"), outputs=("{o}/run",)))
    add(Probe("train --resume a policy (TorchScript)", sub(TR, resume="{w}/policy.pt"), words=("policy.pt",),
              outputs=("{o}/run",)))
    for opt, val, word in (("iterations", "0", "iterations"), ("envs", "4.5", "--envs"), ("envs", "0", "num_envs"),
                           ("iterations", "nan", "--iterations"), ("view_port", "70000", "view.port"),
                           ("init_std", "-1", "init_std")):
        add(Probe(f"train --{opt.replace('_', '-')} {val}", sub(TR, **{opt: val}), words=(word,),
                  outputs=("{o}/run",)))
    add(Probe("train --set ppo.gamma=nan", TR + ["--set", "ppo.gamma=nan"], words=("ppo.gamma",), outputs=("{o}/run",)))
    add(Probe("train --model empty.toml", sub(TR, model="{w}/empty.toml"), words=("empty.toml",),
              outputs=("{o}/run",)))
    add(Probe("train: one iteration", TR, "ok", check=lambda w, o, out: "" if list((o / "run").glob("model_*.pt"))
              else "no checkpoint"))
    add(Probe("train: SIGTERM keeps exported/policy.pt", _sigterm_train, subprocess=True, expect="interrupt"))
    # --- evaluate
    add(Probe("evaluate: a zero policy", E, "ok", check=_json_check("e.json")))
    add(Probe("evaluate --policy a checkpoint", sub(E, policy="{w}/model_4.pt"), words=("model_4.pt", "TorchScript"),
              outputs=("{o}/e.json",)))
    add(Probe("evaluate --policy a crafted pickle", sub(E, policy="{w}/evil.pt"), words=("evil.pt",),
              outputs=("{o}/e.json", "{w}/PAYLOAD_RAN")))
    add(Probe("evaluate --policy with 4 outputs", sub(E, policy="{w}/wrong_policy.pt"), words=("wrong_policy.pt",),
              outputs=("{o}/e.json",)))
    add(Probe("evaluate --out = its policy", sub(E, out="{w}/policy.pt"), words=("--out", "input")))
    for opt, val in (("episodes", "0"), ("dr_volume", "1.5"), ("payload", "nan")):
        add(Probe(f"evaluate --{opt.replace('_', '-')} {val}", sub(E, **{opt: val}),
                  words=(f"--{opt.replace('_', '-')}",)))
    # --- view
    add(Probe("view: a port in use", lambda w, o: _port_in_use(w, o), words=("in use",)))
    for opt, val in (("port", "70000"), ("duration", "nan"), ("commands", "nan,0,0,0,0,0"), ("commands", "2,0,0,0,0,0")):
        add(Probe(f"view --{opt} {val}", sub(V, **{opt: val}), words=(f"--{opt}",)))
    add(Probe("view --scene a file that is not USD", sub(V, scene="{w}/random.usda"), words=("random.usda", "USD")))
    add(Probe("view --log a missing file", ["view", "--log", "{w}/nope.csv", "--port", "0", "--duration", "0.2"],
              words=("nope.csv",)))
    add(Probe("view --log steps.csv for 0.2 s", ["view", "--log", "{w}/steps.csv", "--port", "0", "--duration", "0.2"],
              "ok", check=lambda w, o, out: "" if "replayed" in out else "no replay"))
    return P


# -- running ----------------------------------------------------------------------------------------------------
def _hashes(w: Path) -> dict[str, str]:
    return {str(p.relative_to(w)): hashlib.sha256(p.read_bytes()).hexdigest() for p in w.rglob("*")
            if p.is_file() and "out" not in p.relative_to(w).parts[:1] and ".bake" not in p.name}


def _restore(w: Path, backup: Path) -> None:
    """Put back every workspace file a probe changed or removed; remove what it added outside out/."""
    now, want = _hashes(w), _hashes(backup)
    for rel, h in want.items():
        if now.get(rel) != h:
            (w / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(backup / rel, w / rel)
    for rel in set(now) - set(want):
        (w / rel).unlink(missing_ok=True)


def run_probe(p: Probe, w: Path, o: Path) -> Outcome:
    from corl_warp.cli import main

    o.mkdir(parents=True)
    if p.setup:
        p.setup(w, o)
    before = _hashes(w)
    temps_before = {str(q) for q in w.rglob("*") if ".tmp-" in q.name}  # (a planted one, in setup)
    fmt = lambda a: str(a).format(w=w, o=o)  # noqa: E731
    stdout, stderr = io.StringIO(), io.StringIO()
    rc, problem = None, ""
    try:
        if p.subprocess:
            rc, err, problem = p.argv(w, o)
            stderr.write(err)
        else:
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                if callable(p.argv):
                    rc = p.argv(w, o)
                    rc = rc[0] if isinstance(rc, tuple) else rc
                else:
                    rc = main(["--device", "cpu", *map(fmt, p.argv)])
    except SystemExit as e:
        rc = e.code
    except BaseException:  # noqa: BLE001 - what escaped the command is the finding
        return Outcome(p.name, "traceback", traceback.format_exc(limit=-3).strip().splitlines()[-1])
    err = stderr.getvalue()
    if "Traceback (most recent call last)" in err:
        return Outcome(p.name, "traceback", err.strip().splitlines()[-1])
    after = _hashes(w)
    changed = [k for k in before if before[k] != after.get(k)]
    if changed:
        return Outcome(p.name, "wrong", f"input changed: {changed}")
    temps = [str(q) for q in list(w.rglob("*")) if ".tmp-" in q.name and str(q) not in temps_before]
    if temps:
        return Outcome(p.name, "wrong", f"temporary files left: {temps}")
    if problem:
        return Outcome(p.name, "wrong", problem)
    if p.expect == "interrupt":
        return Outcome(p.name, "correct" if rc == 130 and "interrupted" in err else "wrong", f"status {rc}")
    if p.expect == "ok":
        if rc != 0:
            return Outcome(p.name, "wrong", f"status {rc}: {err.strip()[-300:]}")
        why = p.check(w, o, stdout.getvalue()) if p.check else ""
        return Outcome(p.name, "wrong" if why else "correct", why)
    if rc == 0:
        return Outcome(p.name, "wrong", "status 0 where an error was due")
    left = [fmt(x) for x in p.outputs if Path(fmt(x)).exists()]
    if left:
        return Outcome(p.name, "wrong", f"left behind: {left}")
    message = err.strip().splitlines()[-1] if err.strip() else ""
    missing = [x for x in p.words if fmt(x) not in err]
    if "error" not in err or missing:
        return Outcome(p.name, "wrong", f"unclear error (missing {missing}): {message[:300]}")
    return Outcome(p.name, "clear error", message[:300])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=None, help="run the probes whose name contains this")
    ap.add_argument("--json", default=None, help="write the outcomes here")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    import torch

    torch.set_num_threads(1)
    base = Path(tempfile.mkdtemp(prefix="corl-probes-"))
    w = base / "w"
    w.mkdir()
    make_workspace(w)
    backup = base / "pristine"
    shutil.copytree(w, backup)
    outcomes = []
    todo = [p for p in probes() if args.only is None or args.only in p.name]
    t0 = time.time()
    for k, p in enumerate(todo):
        if (w / "PAYLOAD_RAN").exists():
            outcomes.append(Outcome(p.name, "wrong", "a crafted file's code ran"))
            break
        res = run_probe(p, w, w / "out" / f"p{k:03d}")
        _restore(w, backup)  # a probe that damaged the workspace does not spoil the next ones
        outcomes.append(res)
        print(f"[{res.verdict:>13}] {p.name}: {res.detail}", flush=True)
    counts = {v: sum(o.verdict == v for o in outcomes) for v in ("clear error", "correct", "wrong", "traceback")}
    print(f"\n{len(outcomes)} probes in {time.time() - t0:.0f} s: " + ", ".join(f"{n} {v}" for v, n in counts.items()))
    if args.json:
        Path(args.json).write_text(json.dumps({"counts": counts, "probes": [o.__dict__ for o in outcomes]}, indent=2))
    shutil.rmtree(base, ignore_errors=True)
    return 1 if counts["wrong"] or counts["traceback"] else 0


if __name__ == "__main__":
    sys.exit(main())
