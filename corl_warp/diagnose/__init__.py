"""Model diagnosis: compare a model with measurements, see where it fails, find the missing effect.

    corl-warp diagnose LOG... --model M.toml --out DIR [--add EFFECT|best]
    corl-warp diagnose --table T.csv --model M.toml --out DIR [--add EFFECT|best]

From Python::

    from corl_warp.diagnose import diagnose_logs, add_effect, write_model, write_log_report

    d = diagnose_logs("nominal.toml", ["steps.csv", "multisine.csv"], device="cpu")
    print(d.summary())                     # where it fails, the ranking, the verdict
    if d.best:
        added = add_effect(d.model, d.trials, "best", d)   # fit it; held-out error before/after
        write_model(added, "out", d.model)                  # out/model_plus_<effect>.toml
    write_log_report(d, "out", added)                       # report.json, report.html, PNGs

Method, thresholds and definitions: :mod:`.logs` (pipeline), :mod:`corl_warp.sysid.weakform` (integral
residual), :mod:`.weak` (sensor noise),
:mod:`.candidates` (the effects as column groups), :mod:`.select` (held-out scoring, selection),
:mod:`.null` (significance), :mod:`.where` (manoeuvres), :mod:`.add`, :mod:`.loop` (the loop to its end),
:mod:`.table`, :mod:`.defaults`;
docs/diagnosis.md walks the loop.
"""

from .._lazy import lazy_names

# imported on first use, so that the command line reads :mod:`.defaults` without loading the rest
_WHERE = {"VOCABULARY": "candidates", "TABLE_CANDIDATES": "table", "MANOEUVRES": "where", "LogDiagnosis": "logs",
          "TableDiagnosis": "table", "AddResult": "add", "diagnose_logs": "logs", "diagnose_table": "table",
          "add_effect": "add", "add_effect_table": "table", "write_model": "add", "write_log_report": "report",
          "write_table_report": "report", "diagnose_loop": "loop", "LoopResult": "loop"}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
