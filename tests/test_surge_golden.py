"""The surge trajectory of tests/data: the CPU result is stored, and CUDA must reproduce it
(tests/gpu/test_cuda.py compares the same command on a GPU)."""

from pathlib import Path

import numpy as np

from corl_warp.cli import main
from corl_warp.io.logs import read_log

DATA = Path(__file__).parent / "data"
STATE = ["x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "w", "p", "q", "r"]


def run_surge(tmp_path, device=None):
    out = tmp_path / "log.csv"
    args = ["simulate", "--model", str(DATA / "surge_model.toml"), "--commands", str(DATA / "surge_commands.csv"),
            "--out", str(out)]
    assert main((["--device", device] if device else []) + args) == 0
    return read_log(out)


def test_cpu_surge_reproduces_the_stored_trajectory(tmp_path):
    got = run_surge(tmp_path, "cpu")
    want = read_log(DATA / "surge_log_cpu.csv")
    assert len(got) == len(want) == 401
    np.testing.assert_allclose(got[STATE].to_numpy(), want[STATE].to_numpy(), rtol=0, atol=1e-6)
