"""Finding OpenFOAM and running its tools: environment, timeouts, logs.

Every OpenFOAM tool needs ``WM_PROJECT_DIR`` (the folder holding ``etc/controlDict``) in its
environment; :func:`find_openfoam` takes it from the environment or from the distribution's
install (``/usr/share/openfoam`` for Debian's ``openfoam`` package) and checks the binaries the
case generator uses. A tool runs as a subprocess with its output in a log file, a wall-clock
timeout (the whole process group is killed) and, on Linux, dies with the Python process that
started it, so a killed sweep leaves no solver behind.
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import CorlWarpError

__all__ = ["OpenFOAM", "OpenFOAMNotFound", "FoamRunError", "find_openfoam", "run_tool", "kill_running", "stopping", "allow_runs", "log_tail",
           "REQUIRED_TOOLS"]

REQUIRED_TOOLS = ("blockMesh", "surfaceFeatureExtract", "snappyHexMesh", "topoSet", "checkMesh", "simpleFoam")
_DEFAULT_PROJECT_DIRS = ("/usr/share/openfoam", "/usr/lib/openfoam/openfoam")
_INSTALL_HINT = ("install OpenFOAM (Debian/Ubuntu: 'apt-get install openfoam', which gives v1912) or put its "
                 "binaries on PATH and set WM_PROJECT_DIR to the folder holding etc/controlDict")


class OpenFOAMNotFound(CorlWarpError):
    """OpenFOAM's tools or its WM_PROJECT_DIR are missing."""


class FoamRunError(CorlWarpError):
    """An OpenFOAM tool failed, timed out or was killed; ``log_tail`` holds the end of its log."""

    def __init__(self, message: str, log_tail: str = "", timed_out: bool = False):
        super().__init__(message)
        self.log_tail = log_tail
        self.timed_out = timed_out


@dataclass(frozen=True)
class OpenFOAM:
    """A usable OpenFOAM install: where its tools and its project folder are, and its version."""

    bin_dir: Path
    project_dir: Path
    version: str  # e.g. "v1912 (patch 200626)"

    def env(self) -> dict[str, str]:
        """The environment for an OpenFOAM tool: this process's, plus WM_PROJECT_DIR and the bin folder on PATH."""
        env = dict(os.environ)
        env["WM_PROJECT_DIR"] = str(self.project_dir)
        env["PATH"] = f"{self.bin_dir}{os.pathsep}{env.get('PATH', '')}"
        env.setdefault("OMP_NUM_THREADS", "1")
        return env

    def tool(self, name: str) -> str:
        return str(self.bin_dir / name)


def find_openfoam(path: str | None = None, project_dir: str | None = None) -> OpenFOAM:
    """Locate OpenFOAM or raise :class:`OpenFOAMNotFound` saying what is missing and how to install it.

    ``path`` is the search path for the binaries (default ``$PATH``); ``project_dir`` the
    WM_PROJECT_DIR (default ``$WM_PROJECT_DIR``, else the distribution's folder).
    """
    search = path if path is not None else os.environ.get("PATH", "")
    return _find(search, project_dir if project_dir is not None else os.environ.get("WM_PROJECT_DIR", ""))


@functools.lru_cache(maxsize=8)
def _find(search: str, project_dir: str) -> OpenFOAM:
    found = {t: shutil.which(t, path=search) for t in REQUIRED_TOOLS}
    missing = [t for t, p in found.items() if p is None]
    if missing:
        raise OpenFOAMNotFound(f"OpenFOAM not found: {', '.join(missing)} not on PATH; {_INSTALL_HINT}")
    bin_dir = Path(found["simpleFoam"]).resolve().parent
    candidates = [project_dir] if project_dir else list(_DEFAULT_PROJECT_DIRS)
    proj = next((Path(c) for c in candidates if c and (Path(c) / "etc" / "controlDict").is_file()), None)
    if proj is None:
        where = f"WM_PROJECT_DIR={project_dir}" if project_dir else f"any of {', '.join(_DEFAULT_PROJECT_DIRS)}"
        raise OpenFOAMNotFound(f"OpenFOAM's project folder not found: no etc/controlDict in {where}; {_INSTALL_HINT}")
    env = dict(os.environ, WM_PROJECT_DIR=str(proj))
    try:
        out = subprocess.run([found["simpleFoam"], "-help"], env=env, capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired) as e:
        raise OpenFOAMNotFound(f"OpenFOAM's simpleFoam at {found['simpleFoam']} does not run ({e}); {_INSTALL_HINT}")
    m = re.search(r"Using:\s*OpenFOAM-?(\S*)\s*\((\w+)\)", out)
    patch = re.search(r"patch=(\w+)", out)
    if m is None:
        raise OpenFOAMNotFound(f"{found['simpleFoam']} -help did not report an OpenFOAM version "
                               f"(output began: {out[:200]!r}); {_INSTALL_HINT}")
    version = "v" + (m.group(1) or m.group(2)) + (f" (patch {patch.group(1)})" if patch else "")
    return OpenFOAM(bin_dir=bin_dir, project_dir=proj, version=version)


def log_tail(path: str | os.PathLike, lines: int = 40) -> str:
    """The last ``lines`` lines of a log file ('' if it does not exist)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 16384))
            text = f.read().decode("utf-8", errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


@functools.lru_cache(maxsize=1)
def _pdeathsig_prefix() -> tuple[str, ...]:
    """util-linux ``setpriv`` makes the tool die with the thread that started it (Linux only)."""
    exe = shutil.which("setpriv") if sys.platform.startswith("linux") else None
    return (exe, "--pdeathsig", "KILL", "--") if exe else ()


def run_tool(foam: OpenFOAM, args: list[str], case_dir: str | os.PathLike, log: str | os.PathLike,
             timeout: float | None = None, what: str = "") -> float:
    """Run an OpenFOAM tool in ``case_dir`` with its output in ``log``; the wall seconds it took.

    Raises :class:`FoamRunError` (with the log's tail) on a non-zero exit or after ``timeout``
    seconds; ``what`` names the case in the message.
    """
    case_dir = Path(case_dir).resolve()
    env = foam.env()
    env["PWD"] = str(case_dir)  # OpenFOAM warns, on every line, when PWD is not the working directory
    cmd = [*_pdeathsig_prefix(), foam.tool(args[0]), *args[1:]]
    if _STOP.is_set():
        raise FoamRunError(f"{what or case_dir}: interrupted, {args[0]} not started")
    t0 = time.monotonic()
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, cwd=case_dir, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        with _RUNNING_LOCK:
            _RUNNING.add(proc)
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill(proc)
            raise FoamRunError(f"{what or case_dir}: {args[0]} timed out after {timeout:g} s (killed)",
                               log_tail(log), timed_out=True) from None
        except BaseException:
            _kill(proc)
            raise
        finally:
            with _RUNNING_LOCK:
                _RUNNING.discard(proc)
    if rc != 0 and _STOP.is_set():
        raise FoamRunError(f"{what or case_dir}: interrupted, {args[0]} killed", log_tail(log))
    if rc != 0:
        why = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
        if rc in (-signal.SIGFPE, 128 + signal.SIGFPE) or "sigFpe" in log_tail(log, 80):
            why += ", floating point exception: the solution diverged"
        raise FoamRunError(f"{what or case_dir}: {args[0]} failed ({why}); see the log tail", log_tail(log))
    return time.monotonic() - t0


_RUNNING: set[subprocess.Popen] = set()
_RUNNING_LOCK = threading.Lock()


_STOP = threading.Event()  # set by kill_running: no tool starts until allow_runs()


def stopping() -> bool:
    """True after :func:`kill_running` (an interrupted sweep) until :func:`allow_runs`."""
    return _STOP.is_set()


def allow_runs() -> None:
    """Let tools start again (a new sweep)."""
    _STOP.clear()


def kill_running() -> int:
    """Kill every OpenFOAM tool this process started and that still runs, and start no new one until
    :func:`allow_runs` (an interrupted sweep); how many were killed."""
    _STOP.set()
    with _RUNNING_LOCK:
        procs = list(_RUNNING)
    for p in procs:
        _kill(p)
    return len(procs)


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    proc.wait()
