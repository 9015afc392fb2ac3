"""One BLAS thread while a diagnosis runs.

Its linear algebra is many small problems (Gram matrices of at most ~150 columns, their
eigen-decompositions and Cholesky factors), where BLAS threads bring nothing and, on a shared
machine, spin against other processes (a 150 x 150 ``eigh`` went from 5 ms to 150 ms). Like
threadpoolctl, this finds the OpenBLAS libraries loaded in the process (numpy's and scipy's) and
sets their thread count to 1 for the duration, restoring it after; where that is not possible
(another BLAS, another OS) it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import re

__all__ = ["single_blas_thread", "single_threaded"]


def _openblas_handles():
    out = []
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({m.group(1) for line in f for m in [re.search(r"(/\S*openblas\S*\.so\S*)", line)] if m})
    except OSError:
        return out
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("scipy_openblas", "openblas"):
            for suffix in ("64_", ""):
                setter = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                getter = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                if setter is not None and getter is not None:
                    out.append((setter, getter))
                    break
            else:
                continue
            break
    return out


@contextlib.contextmanager
def single_blas_thread():
    """Run the body with one OpenBLAS thread (see the module docstring)."""
    handles = []
    try:
        for setter, getter in _openblas_handles():
            n = int(getter())
            setter(1)
            handles.append((setter, n))
    except Exception:  # pragma: no cover - best effort
        pass
    try:
        yield
    finally:
        for setter, n in handles:
            try:
                setter(n)
            except Exception:  # pragma: no cover
                pass


def single_threaded(fn):
    """Decorator: run ``fn`` inside :func:`single_blas_thread`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with single_blas_thread():
            return fn(*args, **kwargs)

    return wrapper
