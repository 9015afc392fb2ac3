"""Arguments that several subcommands share, stated once (not a subcommand: no ``register``)."""

from __future__ import annotations

from ..io.validate import positive_float, positive_int

__all__ = ["add_logs", "add_max_gap", "add_step", "add_window"]

#: :data:`corl_warp.io.logs.DEFAULT_MAX_GAP` (not imported: building the parser loads no pandas;
#: tests/test_layout.py checks the two agree)
MAX_GAP = 1.0


def add_logs(p, nargs: str = "+") -> None:
    """The positional trajectory logs."""
    p.add_argument("logs", nargs=nargs, metavar="LOG", help="trajectory logs, CSV or Parquet (docs/spec/data-formats.md)")


def add_max_gap(p) -> None:
    """``--max-gap``: where a log splits into trials."""
    p.add_argument("--max-gap", type=positive_float, default=MAX_GAP,
                   help="largest time step inside a trial [s] (default %(default)s)")


def add_step(p) -> None:
    """``--dt`` and ``--substeps`` of a replay through the simulator."""
    p.add_argument("--dt", type=positive_float, default=None,
                   help="simulator step [s] (default: the log step when uniform, else 0.01 with ZOH resampling)")
    p.add_argument("--substeps", type=positive_int, default=None,
                   help="physics substeps per step (default: 2, more to keep the substep <= 0.01 s)")


def add_window(p) -> None:
    """``--window``: the weak-form window."""
    from ..sysid.defaults import WINDOW

    p.add_argument("--window", type=positive_float, default=WINDOW, help="weak-form window [s] (default %(default)s, hop half of it)")
