"""The MPS service helper, with a stand-in ``nvidia-cuda-mps-control`` on the PATH (this machine has no
GPU): what it is asked to do, the environment processes inherit, and each way it falls back."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest

from corl_warp.train import mps

FAKE = """#!/bin/sh
# records each call (arguments, then what came on stdin) and exits with $FAKE_MPS_RC for -d
if [ "$1" = "-d" ]; then echo "start $CUDA_MPS_PIPE_DIRECTORY" >> "$FAKE_MPS_LOG"; exit ${FAKE_MPS_RC:-0}; fi
echo "cmd $(cat) $CUDA_MPS_PIPE_DIRECTORY" >> "$FAKE_MPS_LOG"
"""


@pytest.fixture
def fake(tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "nvidia-cuda-mps-control"
    exe.write_text(FAKE)
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    log = tmp_path / "calls.txt"
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_MPS_LOG", str(log))
    for k in mps.MPS_ENV:
        monkeypatch.delenv(k, raising=False)
    return log


def test_on_children_inherit_it_and_it_is_stopped(fake, tmp_path, monkeypatch):
    monkeypatch.setattr(mps, "_PROBE", "pass")  # a CUDA process starts under it (there is no GPU here)
    said = []
    with mps.mps_service(tmp_path / "m", said.append) as on:
        assert on
        pipe = os.environ["CUDA_MPS_PIPE_DIRECTORY"]
        assert pipe == str(mps.pipe_folder(tmp_path / "m")) and len(pipe) < 60
        assert (tmp_path / "m" / "log").is_dir()
        child = subprocess.run([sys.executable, "-c", "import os; print(os.environ['CUDA_MPS_PIPE_DIRECTORY'])"],
                               capture_output=True, text=True, check=True)
        assert child.stdout.strip() == pipe
    assert all(k not in os.environ for k in mps.MPS_ENV)  # restored
    calls = fake.read_text().splitlines()
    # a stale daemon in the folder is told to quit, the daemon starts, and it is told to quit at the end
    assert calls == [f"cmd quit {pipe}", f"start {pipe}", f"cmd quit {pipe}"]
    assert said and said[-1].startswith("MPS: on")


def test_daemon_that_does_not_start_falls_back(fake, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_MPS_RC", "1")
    said = []
    with mps.mps_service(tmp_path / "m", said.append) as on:
        assert not on and "CUDA_MPS_PIPE_DIRECTORY" not in os.environ
    assert "did not start" in said[-1]


def test_probe_that_fails_falls_back_and_stops_the_daemon(fake, tmp_path, monkeypatch):
    monkeypatch.setattr(mps, "_PROBE", "raise SystemExit('no CUDA device')")
    said = []
    with mps.mps_service(tmp_path / "m", said.append) as on:
        assert not on and "CUDA_MPS_PIPE_DIRECTORY" not in os.environ
    assert "could not start under the daemon (no CUDA device" in said[-1]
    assert fake.read_text().splitlines()[-1].startswith("cmd quit")


def test_no_control_program(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    said = []
    with mps.mps_service(tmp_path / "m", said.append) as on:
        assert not on
    assert "not on the PATH" in said[-1]


def test_study_uses_it_only_for_several_cells_on_cuda(fake, tmp_path, monkeypatch):
    from corl_warp.study import grid

    monkeypatch.setattr(mps, "_PROBE", "pass")
    s = grid.StudySettings(out=str(tmp_path / "s"))
    with grid._sharing(s, "cuda:0", 4, tmp_path, print) as on:
        assert on
    for settings, device, jobs in ((s, "cpu", 4), (s, "cuda:0", 1), (grid.StudySettings(out="x", mps=False),
                                                                      "cuda:0", 4)):
        with grid._sharing(settings, device, jobs, tmp_path, print) as on:
            assert not on


def test_a_quit_that_waits_for_connected_processes_does_not_hang(fake, tmp_path, monkeypatch):
    """The control command's quit waits while a process (the caller, when it has used CUDA) is still
    connected: the helper leaves it to finish and returns."""
    import time

    monkeypatch.setattr(mps, "_PROBE", "pass")
    exe = tmp_path / "bin" / "nvidia-cuda-mps-control"
    exe.write_text(FAKE.replace('echo "cmd $(cat)', 'sleep 30; echo "cmd $(cat)'))
    monkeypatch.setattr(subprocess.Popen, "communicate",
                        _fast_timeout(subprocess.Popen.communicate), raising=True)
    t = time.perf_counter()
    with pytest.raises(RuntimeError, match="body"):
        with mps.mps_service(tmp_path / "m", lambda *_: None) as on:
            assert on
            raise RuntimeError("body")  # the daemon is stopped (asked to) on the way out of an error too
    assert time.perf_counter() - t < 10


def _fast_timeout(communicate):
    def wrapped(self, input=None, timeout=None):
        quick = input == b"quit\n" and timeout is not None  # only the quit's wait is shortened
        return communicate(self, input, timeout=min(timeout, 1.0) if quick else timeout)

    return wrapped
