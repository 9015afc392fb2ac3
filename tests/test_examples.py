"""The examples run end to end with tiny settings (the full runs are the project's main jobs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
from corl_warp.assets import HULL_DRAG_MODEL, REFERENCE_SDM


def _run(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_train_sdm_missing_model(tmp_path):
    p = _run([str(REPO / "examples" / "train_sdm.py"), "--out", str(tmp_path / "x"), "--model",
              str(tmp_path / "nope.toml"), "--iterations", "1"], timeout=120)
    assert p.returncode != 0
    assert "nope.toml" in p.stderr


def _check_tiny_run(out: Path, stdout: str, iterations: int, episodes: int) -> None:
    """What a tiny main job leaves behind and prints."""
    for name in ("policy.pt", "model.toml", "eval.json", "config.json"):
        assert (out / name).is_file(), name
    assert list(out.glob("events.out.tfevents.*")), "no TensorBoard log"
    report = json.loads((out / "eval.json").read_text())
    assert 0.0 <= report["success_rate"] <= 1.0
    assert report["episodes"] == episodes
    assert report["train_sdm"]["iterations"] == iterations
    # one progress line per iteration, and the paths and the success rate at the end
    assert stdout.count("| reward/step") == iterations
    for where in (out / "policy.pt", out / "model.toml", out / "eval.json"):
        assert str(where) in stdout
    assert "success rate" in stdout
    if REFERENCE_SDM.is_file():  # on the CPU the SDM runs baked, and the example says so
        assert 'mode = "baked"' in (out / "model.toml").read_text()
        assert "a faster evaluation of the same SDM" in stdout


def test_train_sdm_tiny_runs_are_complete_and_deterministic(tmp_path):
    """A tiny main job writes its outputs and says where; the same seed gives the same policy outputs
    and report."""
    import torch

    reports, outs = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        args = [str(REPO / "examples" / "train_sdm.py"), "--out", str(out), "--iterations", "3", "--envs", "64",
                "--episodes", "8", "--seed", "5", "--validate-every", "1"]
        if not REFERENCE_SDM.is_file():  # the SDM weights are made by scripts/make_reference_data.sh
            args += ["--model", str(HULL_DRAG_MODEL)]
        p = _run(args)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
        _check_tiny_run(out, p.stdout, iterations=3, episodes=8)
        # validated over the second half of the plan (iterations 1..3 of 3), on seed 5 + 10,000; an
        # untrained policy reaches no goal, so nothing stops it
        vals = json.loads((out / "validation.json").read_text())
        assert [v["iteration"] for v in vals] == [1, 2, 3] and all(v["success_rate"] < 0.95 for v in vals)
        stop = json.loads((out / "eval.json").read_text())["train_sdm"]["early_stop"]
        assert stop["seed"] == 10_005 and not stop["stopped"] and stop["validations"] == vals
        assert p.stdout.count("validation at iteration") == 3
        reports.append(json.loads((out / "eval.json").read_text()))
        outs.append(out)
    for key in ("success_rate", "final_pos_err_m", "final_ori_err_deg", "control_effort_s"):
        assert reports[0][key] == reports[1][key], key
    x = torch.linspace(-1, 1, 17 * 5).reshape(5, 17)
    a = [torch.jit.load(str(o / "policy.pt"))(x) for o in outs]
    assert torch.equal(a[0], a[1])


def test_train_sdm_stops_at_the_first_validation_that_reaches_the_threshold(tmp_path, monkeypatch):
    """The main job's early stop: training ends at the first validation whose success reaches
    --stop-at (the validation's success faked: 0.5, then 0.97), the policy of that iteration is the one
    exported and evaluated on the held-out episodes, and the held-out evaluation is never the validation."""
    import importlib.util

    import torch

    import corl_warp.train.evaluate as evaluate_module

    real, seeds = evaluate_module.evaluate, []

    def evaluate(cfg, **kw):
        seeds.append(cfg.seed)
        rep = real(cfg, **kw)
        if cfg.seed == 10_007:  # a validation: its success as if the policy had learned
            rep["success_rate"] = 0.5 if len(seeds) == 1 else 0.97
        return rep

    monkeypatch.setattr(evaluate_module, "evaluate", evaluate)
    spec = importlib.util.spec_from_file_location("train_sdm_example", REPO / "examples" / "train_sdm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out, threads = tmp_path / "run", torch.get_num_threads()
    args = ["--out", str(out), "--iterations", "8", "--envs", "32", "--episodes", "4", "--seed", "7",
            "--validate-every", "2", "--stop-at", "0.96"]
    if not REFERENCE_SDM.is_file():
        args += ["--model", str(HULL_DRAG_MODEL)]
    try:
        assert mod.main(args) == 0
    finally:
        torch.set_num_threads(threads)
    assert seeds == [10_007, 10_007, 7]  # validations at iterations 4 and 6, then the held-out evaluation
    report = json.loads((out / "eval.json").read_text())
    run = report["train_sdm"]
    assert run["iterations"] == 8 and run["iterations_run"] == 6
    assert run["early_stop"]["stopped"] and [v["iteration"] for v in run["early_stop"]["validations"]] == [4, 6]
    assert report["episodes"] == 4 and report["seed"] == 7
    # the checkpoint of the last iteration run (rsl-rl counts from 0) and none after it
    assert (out / "model_5.pt").is_file() and not (out / "model_7.pt").exists()
    assert torch.load(out / "model_5.pt", weights_only=True)["iter"] == 5
    assert torch.jit.load(str(out / "policy.pt"))(torch.zeros(1, 17)).shape == (1, 6)
