"""Shared benchmark plumbing: timing with device synchronisation, environment record, JSON output."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def setup_threads(device: str) -> None:
    """One torch thread on the CPU: on a small shared machine more threads thrash."""
    import torch

    if str(device).startswith("cpu"):
        torch.set_num_threads(1)


def environment(device: str) -> dict:
    import numpy
    import torch

    info = {"device": device, "platform": platform.platform(), "python": platform.python_version(),
            "torch": torch.__version__, "numpy": numpy.__version__}
    try:
        import warp as wp
    except ImportError:  # the torch-only benchmarks (bench_ppo_host.py) run without Warp
        cuda = str(device).startswith("cuda")
        info["device_name"] = torch.cuda.get_device_name(device) if cuda else platform.processor() or "cpu"
        return info
    wp.init()
    d = wp.get_device(device)
    info.update(device_name=d.name, warp=wp.config.version)
    try:
        import newton

        info["newton"] = newton.__version__
    except Exception:  # pragma: no cover
        pass
    if d.is_cuda:
        info["cuda_arch"] = d.arch
    else:
        info["cpu_model"], info["cpu_count"] = _cpu_model(), os.cpu_count()
    return info


def _cpu_model() -> str:
    """The CPU's model name and clock as Linux reports them (what makes CPU timings comparable)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or "unknown"
    field = lambda key: next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith(key)), "?")  # noqa: E731
    return f"{field('model name')} at {field('cpu MHz')} MHz"


def timed(fn, device: str, repeat: int, warmup: int = 2) -> float:
    """Median seconds per call of ``fn`` over ``repeat`` calls, synchronising the device."""
    import warp as wp

    for _ in range(warmup):
        fn()
    wp.synchronize_device(device)
    samples = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        samples.append(time.perf_counter() - t)
    samples.sort()
    return samples[len(samples) // 2]


def save(name: str, payload: dict, path: Path | None = None) -> Path:
    """Write ``payload`` as JSON (atomically) to ``path``, or to a new time-stamped file in results/."""
    from corl_warp.io.atomic import atomic_write_text

    RESULTS.mkdir(parents=True, exist_ok=True)
    if path is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = RESULTS / f"{name}-{payload['env']['device'].replace(':', '')}-{stamp}.json"
    atomic_write_text(path, json.dumps(payload, indent=2))
    return path
