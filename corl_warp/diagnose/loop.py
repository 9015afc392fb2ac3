"""The diagnosis loop run to its end: diagnose, add the best effect, diagnose the new model, ... until
nothing is missing (docs/diagnosis.md).

:func:`diagnose_loop` is what a user does by hand with ``corl-warp diagnose --add best`` on each new
model, for several effects missing at once (e.g. a current, quadratic drag and a thruster lag): each
round diagnoses the current model, adds its best significant effect (:func:`~.add.add_effect`, which
refits the model's own parameters and the effects added before) or, when the report carries an
``unexplained`` proposal and no vocabulary effect is significant, the proposed ``polynomial_drag``
(with ``propose``; terms proposed in a later round join those added before); it stops when the
verdict is no longer ``missing``, ``parameters`` or ``unexplained`` with terms, when a vocabulary
effect would be added twice, or after ``max_rounds``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from .defaults import HORIZON

__all__ = ["LoopRound", "LoopResult", "diagnose_loop"]

MAX_ROUNDS = 5


@dataclass
class LoopRound:
    """One round: the diagnosis of the model as it was, and what was added (None: the loop ended)."""

    diagnosis: object
    added: object | None = None

    @property
    def effect(self) -> str | None:
        return None if self.added is None else self.added.effect


@dataclass
class LoopResult:
    """All rounds; ``model`` the last model, ``verdict``/``message`` the last diagnosis'."""

    rounds: list[LoopRound] = field(default_factory=list)

    @property
    def added(self) -> list[str]:
        """The effects added, in order."""
        return [r.effect for r in self.rounds if r.effect is not None]

    @property
    def final(self):
        return self.rounds[-1].diagnosis

    @property
    def verdict(self) -> str:
        return self.final.verdict

    @property
    def message(self) -> str:
        return self.final.message

    @property
    def model(self):
        return self.final.model


def diagnose_loop(model, trials: Sequence, *, max_rounds: int = MAX_ROUNDS, propose: bool = True, seed: int = 0,
                  replicates: int | None = None, horizon: float | None = HORIZON, device=None,
                  velocity_errors: bool = False, log=None, **diagnose_kwargs) -> LoopResult:
    """Diagnose ``model`` on ``trials`` and add the best effect until nothing is missing (see the module
    docstring). ``log``: a callable given one line per round (e.g. ``print``)."""
    from .add import add_effect
    from .logs import diagnose_logs
    from .defaults import NULL_REPLICATES

    kw = dict(seed=seed, replicates=NULL_REPLICATES if replicates is None else replicates, horizon=horizon,
              device=device, velocity_errors=velocity_errors, **diagnose_kwargs)
    out = LoopResult()
    for k in range(max_rounds):
        d = diagnose_logs(model, trials=trials, **kw)
        rnd = LoopRound(d)
        out.rounds.append(rnd)
        effect = d.best
        if effect is None and propose and getattr(d, "unexplained", None) and d.unexplained.get("terms"):
            effect = "polynomial_drag"
        if log is not None:
            log(f"round {k + 1}: {d.verdict}: {d.message}")
        again = effect in out.added and not (effect == "polynomial_drag" and d.best is None)  # new terms: join them
        if effect is None or d.verdict not in ("missing", "parameters", "unexplained") or again:
            break
        rnd.added = add_effect(model, trials, effect, d, horizon=horizon, device=device)
        model = rnd.added.model
        if log is not None:
            log(f"  added {effect}: held-out residual error x{rnd.added.improvement():.3f}")
    return out
