"""Reading torch files safely: tensors and plain containers only, never Python objects.

Every ``.pt`` file a user can pass (SDM weights, SDM training checkpoints, PPO checkpoints given to
``--resume``) is read with :func:`load_tensors`: ``torch.load(weights_only=True)``, whose unpickler
builds only tensors, numbers, strings and lists/dicts/tuples of them, so a crafted file cannot run
code. A file that needs more is refused with an :class:`~corl_warp.errors.InputError` that says
so, without torch's advice to retry unsafely.
"""

from __future__ import annotations

import os
import pickle
import warnings
import zipfile
from pathlib import Path

from ..errors import InputError

__all__ = ["load_tensors"]


def load_tensors(path: str | os.PathLike, what: str = "torch file", map_location="cpu", hint: str = ""):
    """The content of the torch file ``path`` (tensors and plain containers only).

    Raises InputError naming the file when it does not exist, is not a torch file (truncated,
    another format) or holds Python objects besides tensors and plain containers; ``what`` names
    the expected kind of file in the message, ``hint`` is appended to it.
    """
    import torch

    path = Path(path)
    tail = f"; {hint}" if hint else ""
    if not path.is_file():
        raise InputError(f"{what} '{path}' " + ("is a folder" if path.is_dir() else "does not exist") + tail)
    try:
        with warnings.catch_warnings():  # torch's notes on pickle protocols of foreign files
            warnings.simplefilter("ignore")
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "Unsupported global" in str(e):  # a class or function to call: what a crafted file runs
            raise InputError(f"{path}: refused: the {what} holds Python objects besides tensors and plain "
                             f"containers (loading it could run code from the file){tail}") from None
        raise InputError(f"{path}: not a readable {what} (not a torch file, or an unsupported pickle){tail}") from None
    except (RuntimeError, EOFError, ValueError, TypeError, KeyError, AttributeError, IndexError, zipfile.BadZipFile,
            UnicodeDecodeError, OSError) as e:
        reason = "truncated or not a torch file" if not isinstance(e, OSError) else (e.strerror or str(e))
        raise InputError(f"{path}: not a readable {what} ({reason}){tail}") from None
