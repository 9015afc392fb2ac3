"""The ``corl-warp`` command line.

Each module in this package that defines ``register(subparsers)`` adds its subcommands;
a subcommand sets ``func(args) -> int`` with ``parser.set_defaults(func=...)``.
Modules are discovered, so adding a command is adding a module.

The boundary (docs/inputs.md): numbers are checked by the ``argparse`` types of
:mod:`corl_warp.io.validate`, outputs by :func:`corl_warp.io.outputs.check_outputs` before any
work, files by their readers; a :class:`~corl_warp.errors.CorlWarpError` or an ``OSError`` (a
file that cannot be read or written) ends the command with a one-line message and status 1.
SIGTERM stops a command as Ctrl-C does (status 130): temporary files are removed and resumable
commands keep what they finished.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ..errors import CorlWarpError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="corl-warp", description="Underwater vehicles on Warp and Newton.")
    parser.add_argument("--device", default=None, help="Warp/torch device: cpu, cuda, cuda:0 (default: cuda if present)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading

    parser = build_parser()
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no per-module compile chatter on the command line
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = None
    if threading.current_thread() is threading.main_thread():  # SIGTERM unwinds like Ctrl-C
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.func(args) or 0)
    except CorlWarpError as e:
        print(f"corl-warp {args.command}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # a file that cannot be read or written: the system's reason, with the file
        name = f" '{e.filename}'" if getattr(e, "filename", None) else ""
        print(f"corl-warp {args.command}: error:{name} {e.strerror or e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"corl-warp {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
