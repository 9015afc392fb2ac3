"""The examples run end to end with tiny settings (the full runs are the project's main jobs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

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
                "--episodes", "8", "--seed", "5"]
        if not REFERENCE_SDM.is_file():  # the SDM weights are made by scripts/make_reference_data.sh
            args += ["--model", str(HULL_DRAG_MODEL)]
        p = _run(args)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
        _check_tiny_run(out, p.stdout, iterations=3, episodes=8)
        reports.append(json.loads((out / "eval.json").read_text()))
        outs.append(out)
    for key in ("success_rate", "final_pos_err_m", "final_ori_err_deg", "control_effort_s"):
        assert reports[0][key] == reports[1][key], key
    x = torch.linspace(-1, 1, 17 * 5).reshape(5, 17)
    a = [torch.jit.load(str(o / "policy.pt"))(x) for o in outs]
    assert torch.equal(a[0], a[1])
