"""Training in several processes on the CPU (gloo): two processes train a tiny pose task, hold the same
policy after every update while seeing different worlds, rank 0 alone writes; its checkpoint resumes on
two processes (``corl-warp train --nproc 2``) and on one. Also the pieces: the per-rank device, the
``--nproc`` check and command, the study's spread of cells over GPUs (no GPU needed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from corl_warp.errors import InputError
from corl_warp.train.config import TrainConfig, apply_overrides, override_items
from corl_warp.train.distributed import Ranks, check_nproc, rank_device, rank_seed, ranks_from_env

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from _dist_worker import tiny_config  # noqa: E402


def _env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    if sys.platform.startswith("linux"):  # gloo on the loopback: a CI container's host name may not route
        env.setdefault("GLOO_SOCKET_IFNAME", "lo")
    return env


def _run(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    p = subprocess.run([sys.executable, *args], cwd=REPO, env=_env(), capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p


def _flat(ckpt: dict) -> np.ndarray:
    return torch.cat([t.reshape(-1).double() for k in ("actor_state_dict", "critic_state_dict")
                      for t in ckpt[k].values()]).numpy()


def test_two_processes_keep_one_policy_and_rank_0_alone_writes(tmp_path):
    out, dumps = tmp_path / "two", tmp_path / "dumps"
    dumps.mkdir()
    # 5 iterations planned; process 1 asks to stop after iteration index 2: both stop there
    _run(["-m", "torch.distributed.run", "--standalone", "--nnodes", "1", "--nproc-per-node", "2",
          str(REPO / "tests" / "_dist_worker.py"), str(out), str(dumps), "5", "2"])
    for rank in (0, 1):
        assert sorted(p.name for p in dumps.glob(f"rank{rank}_it*.npy")) == [f"rank{rank}_it{i}.npy" for i in range(3)]
    previous = None
    for it in range(3):
        a, b = np.load(dumps / f"rank0_it{it}.npy"), np.load(dumps / f"rank1_it{it}.npy")
        ia, ib = (json.loads((dumps / f"rank{r}_it{it}.json").read_text()) for r in (0, 1))
        # the same policy (weights, action std, observation normaliser) in both processes after every update
        np.testing.assert_array_equal(a, b)
        assert ia["obs_sum"] != ib["obs_sum"]  # ... trained on different worlds (rank-dependent seeds)
        assert ia["learning_rate"] == ib["learning_rate"]
        assert (ia["backend"], ia["device"], ia["world_size"]) == ("gloo", "cpu", 2)
        assert ia["writer"] and not ib["writer"]  # rsl-rl logs and checkpoints only where a writer is
        if previous is not None:
            assert np.abs(a - previous).max() > 1e-5  # and the policy does change
        previous = a
    # rank 0's files only: one TensorBoard log, the checkpoints of save_interval 2 and of the stop
    assert sorted(p.name for p in out.glob("model_*.pt")) == ["model_0.pt", "model_2.pt"]
    assert len(list(out.glob("events.out.tfevents.*"))) == 1
    ckpt = torch.load(out / "model_2.pt", weights_only=True)
    assert ckpt["iter"] == 2
    np.testing.assert_array_equal(_flat(ckpt), np.load(dumps / "rank0_it2.npy"))
    assert json.loads((out / "config.json").read_text())["processes"] == 2

    # the multi-process checkpoint resumed on two processes, through the --nproc launcher
    out2 = tmp_path / "two_resumed"
    p = _run(["-m", "corl_warp.cli", "--device", "cpu", "train", "--nproc", "2", "--envs", "16", "--hidden", "16", "16",
              "--obs-normalization", "--final-std", "0.5", "--std-anneal-start", "0", "--steps-per-env", "8",
              "--seed", "3", "--iterations", "1", "--save-interval", "2", "--no-export",
              "--resume", str(out / "model_2.pt"), "--out", str(out2), "--set", "ppo.num_mini_batches=2"])
    assert "torch.distributed.run" in p.stdout and "--nproc-per-node 2" in p.stdout
    assert p.stdout.count("it 4/4 ") == 1  # one line per iteration: rank 0 alone prints
    assert "resumed from" in p.stdout and "training 16 envs on each of 2 processes (cpu, gloo)" in p.stdout
    assert sorted(q.name for q in out2.glob("model_*.pt")) == ["model_3.pt"]

    # ... and on one process
    from corl_warp.train.runner import train

    out1 = tmp_path / "one_resumed"
    res = train(tiny_config(str(out1), 1, resume=str(out2 / "model_3.pt")), print_fn=lambda *a, **k: None)
    assert [r["it"] for r in res.history] == [4]
    assert res.checkpoint == out1 / "model_4.pt" and res.checkpoint.is_file()
    assert json.loads((out1 / "config.json").read_text())["processes"] == 1


def test_ranks_and_devices():
    assert ranks_from_env({}) == Ranks(0, 0, 1)
    r = ranks_from_env({"RANK": "3", "LOCAL_RANK": "1", "WORLD_SIZE": "4"})
    assert (r.rank, r.local_rank, r.world_size, r.distributed, r.main) == (3, 1, 4, True, False)
    for bad in ({"RANK": "x", "WORLD_SIZE": "2"}, {"RANK": "2", "WORLD_SIZE": "2"}, {"WORLD_SIZE": "0"}):
        with pytest.raises(InputError, match="RANK|WORLD_SIZE"):
            ranks_from_env(bad)
    assert rank_device(None, r, cuda_available=False) == "cpu"
    assert rank_device("cpu", r, cuda_available=True) == "cpu"
    with pytest.raises(InputError, match="cuda:1 here"):
        rank_device("cuda:0", r, cuda_available=True)
    assert rank_seed(7, Ranks(0, 0, 2)) == 7 and rank_seed(7, Ranks(1, 1, 2)) != 7


def test_nproc_is_checked_against_the_gpus():
    check_nproc(8, "cpu", 0)  # any count on the CPU (gloo)
    check_nproc(2, "cuda:0", 2)
    with pytest.raises(InputError, match="--nproc 3: only 2 GPU"):
        check_nproc(3, "cuda:0", 2)
    with pytest.raises(InputError, match="--nproc"):
        check_nproc(0, "cpu", 0)


def test_nproc_refuses_bad_inputs_before_starting_processes(tmp_path, capsys):
    from corl_warp.cli import main

    rc = main(["--device", "cpu", "train", "--nproc", "2", "--resume", str(tmp_path / "nope.pt"),
               "--out", str(tmp_path / "run")])
    out, err = capsys.readouterr()
    assert rc == 1 and "nope.pt" in err and "launching" not in out
    rc = main(["--device", "cpu", "train", "--nproc", "2", "--model", str(tmp_path / "missing.toml"),
               "--out", str(tmp_path / "run")])
    out, err = capsys.readouterr()
    assert rc == 1 and "missing.toml" in err and "launching" not in out


def test_nproc_passes_every_setting_on():
    from corl_warp.cli import build_parser
    from corl_warp.cli.train import config_from_args, launch_argv

    cfg = apply_overrides(TrainConfig(), ["env.num_envs=16", "policy.hidden_dims=32,8", "policy.final_std=0.25",
                                          "env.reward_overrides=p_scale=3,lambda_pw=1", "export=false",
                                          "resume=runs/x/model_5.pt", "env.spawn_yaw_range=0.1234567890123"])
    items = override_items(cfg)
    assert apply_overrides(TrainConfig(), items) == cfg
    assert override_items(TrainConfig()) == []
    args = build_parser().parse_args(launch_argv(cfg, "cpu", threads=2))
    assert config_from_args(args) == replace(cfg, device="cpu") and args.threads == 2 and args.nproc is None


def test_study_cells_spread_over_the_gpus():
    from corl_warp.study.grid import cell_devices

    assert cell_devices("cuda", "cuda:0", 10, 4, jobs=8) == [f"cuda:{k % 4}" for k in range(10)]
    assert cell_devices(None, "cuda:0", 3, 2, jobs=4) == ["cuda:0", "cuda:1", "cuda:0"]
    assert cell_devices("cuda:1", "cuda:1", 3, 4, jobs=4) == ["cuda:1"] * 3  # a pinned GPU keeps every cell
    assert cell_devices(None, "cpu", 3, 0, jobs=2) == [None] * 3  # the CPU as before
    assert cell_devices(None, "cuda:0", 3, 4, jobs=1) == [None] * 3  # one process: the one device
