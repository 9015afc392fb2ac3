"""The ``corl-warp`` command line.

Each module in this package that defines ``register(subparsers)`` adds its subcommands;
a subcommand sets ``func(args) -> int`` with ``parser.set_defaults(func=...)``.
Modules are discovered, so adding a command is adding a module.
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no per-module compile chatter on the command line
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CorlWarpError as e:
        print(f"corl-warp {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
