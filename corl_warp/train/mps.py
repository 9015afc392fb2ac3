"""Several trainings on one GPU at the same time: NVIDIA's Multi-Process Service (MPS).

Separate processes on one GPU take turns: the driver gives each CUDA context a time slice, and
their kernels never run at once. A captured PPO iteration is a chain of small kernels that leave
most of the GPU's multiprocessors idle, so K processes in turn run barely faster than one. Under
MPS the processes' kernels go through one server context and run side by side.

:func:`mps_service` starts a private control daemon (``nvidia-cuda-mps-control -d``, its pipe and log
folder, log folder in a folder of the caller's), points this process's environment at it, so that processes
started afterwards (``spawn``, ``subprocess``) connect to it, checks that a CUDA process can start
under it, and on exit stops it and restores the environment. It changes no device setting. When
the GPU cannot take an MPS server (no ``nvidia-cuda-mps-control`` on the PATH, a compute mode or
another user's server that refuses it), it says why and yields ``False``: the processes then share
the GPU by time slices, as without it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["mps_service", "pipe_folder", "MPS_ENV"]

#: the environment variables that point CUDA processes at an MPS control daemon
MPS_ENV = ("CUDA_MPS_PIPE_DIRECTORY", "CUDA_MPS_LOG_DIRECTORY")

_PROBE = "import torch; x = torch.ones(8, device='cuda'); assert float(x.sum()) == 8.0"


def pipe_folder(folder: Path) -> Path:
    """The daemon's pipe folder for ``folder``: short (its socket's path must fit a Unix socket name,
    about 100 characters, which a study folder's need not) and the same for the same folder (so a
    daemon left by a killed run is found and stopped)."""
    digest = hashlib.sha1(str(Path(folder).resolve()).encode()).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / f"corl-mps-{digest}"


def _quit(exe: str, env: dict) -> None:
    """Tell the daemon to quit. It quits once no process is connected to it, and its control command
    waits for that: when the caller itself has used CUDA under it, the command is left to finish
    when the caller exits."""
    ctl = subprocess.Popen([exe], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           env=env)
    try:
        ctl.communicate(b"quit\n", timeout=10)
    except subprocess.TimeoutExpired:
        pass


@contextlib.contextmanager
def mps_service(folder: str | Path, say=print):
    """Run the body with an MPS daemon whose folders are under ``folder`` (created); yields whether it is
    in use. Processes started in the body inherit it."""
    exe = shutil.which("nvidia-cuda-mps-control")
    if exe is None:
        say("MPS: nvidia-cuda-mps-control is not on the PATH; the processes share the GPU by time slices")
        yield False
        return
    folder = Path(folder).resolve()
    dirs = {"CUDA_MPS_PIPE_DIRECTORY": pipe_folder(folder), "CUDA_MPS_LOG_DIRECTORY": folder / "log"}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, **{k: str(v) for k, v in dirs.items()})
    _quit(exe, env)  # a daemon left in these folders by a run that was killed
    started = subprocess.run([exe, "-d"], env=env, capture_output=True, text=True, timeout=60)
    if started.returncode != 0:
        say(f"MPS: the daemon did not start ({(started.stderr or started.stdout).strip()}); "
            "the processes share the GPU by time slices")
        yield False
        return
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=180)
        if probe.returncode != 0:
            tail = (probe.stderr.strip().splitlines() or ["no output"])[-1]
            say(f"MPS: a CUDA process could not start under the daemon ({tail}; log in {dirs['CUDA_MPS_LOG_DIRECTORY']}); "
                "the processes share the GPU by time slices")
            yield False
            return
        saved = {k: os.environ.get(k) for k in MPS_ENV}
        os.environ.update({k: str(v) for k, v in dirs.items()})
        say(f"MPS: on (daemon folders in {folder})")
        try:
            yield True
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    finally:
        _quit(exe, env)
