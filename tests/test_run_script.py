"""run.py's choice of torch build: never a CUDA build on a machine without an NVIDIA GPU."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_py():
    spec = importlib.util.spec_from_file_location("corl_warp_run_script", REPO / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# requirements as PyPI's Linux torch wheels and PyTorch's CPU-index wheels declare them
CUDA_REQS = ['filelock', 'nvidia-cudnn-cu13==9.24.0.43; platform_system == "Linux"',
             'nvidia-nccl-cu13==2.30.7; platform_system == "Linux"', "sympy>=1.13.3"]
CPU_REQS = ["filelock", "typing-extensions>=4.10.0", "sympy>=1.13.3", "networkx>=2.5.1", "jinja2", "fsspec>=0.8.5"]


@pytest.mark.parametrize("version, requires, on_linux, cuda", [
    ("2.13.0+cpu", CPU_REQS, True, False),  # PyTorch's CPU index
    ("2.13.0+cu128", CPU_REQS, True, True),  # PyTorch's CUDA index: the label says it
    ("2.14.1", CUDA_REQS, True, True),  # PyPI on Linux: CUDA libraries as dependencies
    ("2.14.1", CUDA_REQS, False, False),  # the same requirements do not apply off Linux (PyPI's macOS/Windows wheels)
    ("2.14.1", CPU_REQS, True, False),  # no nvidia-* requirement: a CPU build
])
def test_cuda_build_detection(run_py, monkeypatch, version, requires, on_linux, cuda):
    monkeypatch.setattr(sys, "platform", "linux" if on_linux else "darwin")
    assert run_py.is_cuda_build({"version": version, "requires": requires, "url": "?"}) is cuda


@pytest.mark.parametrize("script, found", [
    ("echo 'GPU 0: NVIDIA H100 80GB HBM3 (UUID: GPU-0)'", True),
    ("echo 'NVIDIA-SMI has failed because it could not communicate with the NVIDIA driver' >&2; exit 9", False),
    (None, False),  # no nvidia-smi at all
])
def test_gpu_detection(run_py, monkeypatch, tmp_path, script, found):
    if os.name == "nt":
        pytest.skip("shell script stand-in for nvidia-smi")
    if script is not None:
        smi = tmp_path / "nvidia-smi"
        smi.write_text(f"#!/bin/sh\n{script}\n")
        smi.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert run_py.has_nvidia_gpu() is found


def test_stamp_follows_pyproject(run_py, monkeypatch, tmp_path):
    """The environment is reused only while pyproject.toml (and the torch pin) are unchanged."""
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    monkeypatch.setattr(run_py, "ROOT", tmp_path)
    first = run_py.wanted_stamp()
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\nversion = '2'\n")
    assert run_py.wanted_stamp() != first
    assert run_py.wanted_stamp()["torch"] == run_py.TORCH
