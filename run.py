#!/usr/bin/env python3
"""Set up the project's environment and run the main job or the tests: all a fresh machine needs is Python 3.11+.

    python3 run.py main [ARGS...]    # the main job: examples/train_sdm.py ARGS (train a pose controller on the SDM, evaluate it)
    python3 run.py test [ARGS...]    # the test suite: pytest -q ARGS
    python3 run.py env               # only create or update the environment

The environment is ``.venv`` in the repository: created on first use with this Python, then torch,
then the package in editable mode with its test extras (``pip install -e ".[dev]"``). It is reused
while ``pyproject.toml`` is unchanged (a stamp file in ``.venv`` holds its hash).

Torch: on a machine without an NVIDIA GPU the CPU build is installed, never the multi-GB CUDA build.
The torch that pip would install is resolved first (``pip install --dry-run --report``, no download);
where that is a CUDA build (Linux wheels that require ``nvidia-*`` packages) and ``nvidia-smi`` finds
no GPU, torch comes from PyTorch's CPU index instead. Set ``CORL_WARP_TORCH_INDEX`` to an index URL
to choose where torch comes from, or to ``default`` to take what pip resolves.

Standard library only, so that it runs before anything is installed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
STAMP = VENV / ".corl_warp_env.json"
TORCH = "torch==2.13.0"  # the version the project is tested with (pyproject.toml allows >= 2.6)
TORCH_CPU_INDEX = "https://download.pytorch.org/whl/cpu"
MAIN_JOB = ROOT / "examples" / "train_sdm.py"


def say(msg: str) -> None:
    print(f"[run.py] {msg}", flush=True)


def venv_python() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def pip(*args: str, capture: bool = False) -> subprocess.CompletedProcess:
    cmd = [str(venv_python()), "-m", "pip", "--disable-pip-version-check", *args]
    return subprocess.run(cmd, check=not capture, capture_output=capture, text=True)


def wanted_stamp() -> dict:
    return {"pyproject_sha256": hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest(),
            "torch": TORCH, "python": sys.version.split()[0], "torch_index": os.environ.get("CORL_WARP_TORCH_INDEX", "")}


def env_is_current() -> bool:
    try:
        return venv_python().is_file() and json.loads(STAMP.read_text()) == wanted_stamp()
    except (OSError, ValueError):
        return False


def has_nvidia_gpu() -> bool:
    smi = shutil.which("nvidia-smi")
    if smi is None:
        return False
    try:
        out = subprocess.run([smi, "-L"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and "GPU" in out.stdout


def resolve_torch() -> dict | None:
    """What ``pip install TORCH`` would install here (name, version, url, requirements), without
    downloading it; None if pip cannot resolve it."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        p = pip("install", "--dry-run", "--ignore-installed", "--no-deps", "--quiet", "--report", str(report), TORCH,
                capture=True)
        if p.returncode != 0 or not report.is_file():
            say(f"pip could not resolve {TORCH}:\n{p.stderr.strip()}")
            return None
        items = json.loads(report.read_text()).get("install", [])
    if not items:
        return None
    meta = items[0].get("metadata", {})
    return {"version": meta.get("version", "?"), "url": items[0].get("download_info", {}).get("url", "?"),
            "requires": meta.get("requires_dist") or []}


def is_cuda_build(info: dict) -> bool:
    """A torch wheel built for CUDA: a ``+cu...`` version, or (PyPI's Linux wheels) one that requires nvidia-* packages."""
    local = info["version"].partition("+")[2]
    if local.startswith("cu"):
        return True
    if local.startswith("cpu"):
        return False
    return sys.platform.startswith("linux") and any(r.lower().startswith("nvidia-") for r in info["requires"])


def install_torch() -> None:
    p = subprocess.run([str(venv_python()), "-c", "import torch; print(torch.__version__)"], capture_output=True,
                       text=True)
    if p.returncode == 0:
        say(f"torch {p.stdout.strip()} is already installed in .venv")
        return
    index = os.environ.get("CORL_WARP_TORCH_INDEX", "")
    if index == "default":
        say(f"installing {TORCH} as pip resolves it (CORL_WARP_TORCH_INDEX=default)")
        pip("install", "-q", TORCH)
        return
    if index:
        say(f"installing {TORCH} from {index} (CORL_WARP_TORCH_INDEX)")
        pip("install", "-q", "--index-url", index, TORCH)
        return
    gpu = has_nvidia_gpu()
    info = resolve_torch()
    if info is not None and (gpu or not is_cuda_build(info)):
        kind = "CUDA" if is_cuda_build(info) else "CPU"
        say(f"installing torch {info['version']} ({kind} build{', NVIDIA GPU found' if gpu else ''}) from {info['url']}")
        pip("install", "-q", TORCH)
        return
    what = f"a CUDA build ({info['version']})" if info is not None else "nothing"
    say(f"no NVIDIA GPU here and pip resolves {TORCH} to {what}: installing the CPU build from {TORCH_CPU_INDEX}")
    p = subprocess.run([str(venv_python()), "-m", "pip", "--disable-pip-version-check", "install", "-q",
                        "--index-url", TORCH_CPU_INDEX, TORCH])
    if p.returncode != 0:
        sys.exit(f"[run.py] could not install torch's CPU build from {TORCH_CPU_INDEX}. Point CORL_WARP_TORCH_INDEX at "
                 "an index that has it, or set CORL_WARP_TORCH_INDEX=default to accept the build pip resolves.")


def ensure_env() -> Path:
    """Create or update .venv; return its Python."""
    if env_is_current():
        return venv_python()
    if sys.version_info < (3, 11):
        sys.exit(f"[run.py] Python >= 3.11 is needed, this is {sys.version.split()[0]}")
    if not venv_python().is_file():
        say(f"creating {VENV.relative_to(ROOT)} with Python {sys.version.split()[0]} (first time: a few minutes)")
        venv.EnvBuilder(with_pip=True, clear=VENV.exists()).create(VENV)
    else:
        say(f"updating {VENV.relative_to(ROOT)} (pyproject.toml changed or the last set-up did not finish)")
    STAMP.unlink(missing_ok=True)
    install_torch()
    say('installing the package and its test extras: pip install -e ".[dev]"')
    pip("install", "-q", "-e", f"{ROOT}[dev]")
    STAMP.write_text(json.dumps(wanted_stamp(), indent=1) + "\n")
    say("environment ready")
    return venv_python()


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("main", "test", "env"):
        print(__doc__.split("\n\n")[1])
        return 2
    what, rest = argv[0], argv[1:]
    python = ensure_env()
    if what == "env":
        return 0
    cmd = [str(python), str(MAIN_JOB), *rest] if what == "main" else [str(python), "-m", "pytest", "-q", *rest]
    env = dict(os.environ, VIRTUAL_ENV=str(VENV))
    env.pop("PYTHONPATH", None)  # the editable install in .venv is what runs, not another checkout
    env.pop("PYTHONHOME", None)
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
