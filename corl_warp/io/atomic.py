"""Atomic file output: write to a temporary file beside the target, then rename.

A crash or Ctrl-C never leaves a half-written dataset, table or checkpoint behind. The temporary
file is named ``.<target name>.tmp-<pid>-<random><suffix>``; one left by a process that was
killed (SIGKILL, power loss) is removed by the next atomic write of the same target.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_files", "write_frame", "temp_prefix",
           "remove_stale_temps"]


def temp_prefix(target: str | os.PathLike) -> str:
    """The name prefix of the temporary files of writes to ``target`` (before the pid)."""
    return f".{Path(target).name}.tmp-"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by another user
        return True
    return True


def remove_stale_temps(target: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of interrupted writes to ``target`` whose process is gone; the
    paths removed."""
    target = Path(target)
    prefix = temp_prefix(target)
    removed = []
    try:
        names = os.listdir(target.parent if str(target.parent) else ".")
    except OSError:
        return removed
    for name in names:
        if not name.startswith(prefix):
            continue
        pid = name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            with contextlib.suppress(OSError):
                (target.parent / name).unlink()
                removed.append(target.parent / name)
    return removed


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success.

    The temporary file keeps the target's suffix (so writers that infer the format from
    the name, e.g. ``DataFrame.to_parquet`` or ``torch.save``, still work). On any
    exception the temporary file is removed and the target is left untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(target)
    fd, tmp = tempfile.mkstemp(prefix=f"{temp_prefix(target)}{os.getpid()}-",
                               suffix=suffix if suffix is not None else target.suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():
            os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(target: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)


def atomic_write_files(out_dir: str | os.PathLike, files: dict[str, bytes | str]) -> list[Path]:
    """Write each ``{name: content}`` into ``out_dir`` atomically (bytes as-is, str as text); the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in files.items():
        with atomic_path(out_dir / name) as tmp:
            tmp.write_bytes(data) if isinstance(data, bytes) else tmp.write_text(data)
        written.append(out_dir / name)
    return written


def write_frame(df, target: str | os.PathLike, fmt: str | None = None) -> Path:
    """Write a DataFrame atomically as CSV or Parquet (``fmt``, or by the file's suffix)."""
    target = Path(target)
    fmt = fmt or ("parquet" if target.suffix in (".parquet", ".pq") else "csv")
    with atomic_path(target) as tmp:
        if fmt == "csv":
            df.to_csv(tmp, index=False)
        else:
            df.to_parquet(tmp, index=False)
    return target
