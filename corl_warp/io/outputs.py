"""Outputs checked before any work starts: writable, not an input, a file where a file is meant.

Every subcommand calls :func:`check_outputs` first, with what it will write and what it reads,
so that a wrong ``--out`` fails at once, before a long computation, and never destroys an input.
"""

from __future__ import annotations

import fnmatch
import os
import tempfile
from pathlib import Path
from typing import Iterable, Mapping

from ..assets import locate
from ..errors import InputError

__all__ = ["check_outputs"]

PathLike = str | os.PathLike


def _inputs(inputs) -> list[tuple[str, Path]]:
    """(label, path) of each input that exists (``assets/...`` names found in the package)."""
    items = inputs.items() if isinstance(inputs, Mapping) else ((None, p) for p in inputs)
    out = []
    for label, value in items:
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if v is None or not isinstance(v, (str, os.PathLike)):
                continue
            p = locate(v)
            if p.exists():
                out.append((label or str(v), p))
    return out


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _writable_folder(folder: Path, label: str, target: Path) -> None:
    """The nearest existing ancestor of ``folder`` must be a folder in which a file can be created."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{label} '{target}': cannot be written: '{probe}' is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".corl-warp-write-check.", dir=probe)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise InputError(f"{label} '{target}': cannot be written in '{probe}' ({e.strerror or e})") from None


def check_outputs(files: Mapping[str, PathLike | None] | None = None,
                  dirs: Mapping[str, tuple[PathLike | None, Iterable[str]]] | None = None,
                  inputs: Mapping[str, PathLike | Iterable[PathLike] | None] | Iterable[PathLike] = ()) -> None:
    """Refuse outputs that cannot be written or would replace an input, before any work starts.

    Args:
        files: ``{label: path}`` of each file the command writes (label: the option, e.g. ``"--out"``).
        dirs: ``{label: (folder, names)}`` of each folder the command writes into, with the names
            (glob patterns) of the files it writes there.
        inputs: ``{label: path or paths}`` (or a list) of the files the command reads.

    Raises :class:`InputError` naming the option and the path when a file output is a folder, a
    folder output is a file, an output is one of the inputs (or, for a folder, one of its
    outputs' names matches an input in it), or the place cannot be written.
    """
    ins = _inputs(inputs)
    for label, path in (files or {}).items():
        if path is None:
            continue
        p = Path(path)
        if str(path).endswith(("/", os.sep)) or p.is_dir():
            raise InputError(f"{label} '{path}': is a folder; a file name is meant here")
        for in_label, q in ins:
            if _same(p, q):
                raise InputError(f"{label} '{path}': is also an input of this command ({in_label}); writing it "
                                 f"would destroy that input: choose another output name")
        if p.exists() and not p.is_file():
            raise InputError(f"{label} '{path}': exists and is not a regular file")
        _writable_folder(p.parent if str(p.parent) else Path("."), label, p)
    for label, (folder, names) in (dirs or {}).items():
        if folder is None:
            continue
        d = Path(folder)
        names = list(names)
        for in_label, q in ins:
            if _same(d, q):
                raise InputError(f"{label} '{folder}': is also an input of this command ({in_label})")
            if _same(q.parent, d) and any(fnmatch.fnmatch(q.name, n) for n in names):
                raise InputError(f"{label} '{folder}': the command writes '{q.name}' there, which is an input "
                                 f"({in_label}); writing it would destroy that input: choose another folder")
        if d.exists() and not d.is_dir():
            raise InputError(f"{label} '{folder}': is a file; a folder is meant here")
        _writable_folder(d, label, d)
