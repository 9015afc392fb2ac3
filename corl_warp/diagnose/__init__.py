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

Method, thresholds and definitions: :mod:`.logs` (pipeline), :mod:`.weak` (integral residual),
:mod:`.candidates` (the effects as column groups), :mod:`.select` (held-out scoring, selection),
:mod:`.null` (significance), :mod:`.where` (manoeuvres), :mod:`.add`, :mod:`.table`;
docs/diagnosis.md walks the loop.
"""

from .add import AddResult, add_effect, write_model
from .candidates import VOCABULARY
from .logs import LogDiagnosis, diagnose_logs
from .report import write_log_report, write_table_report
from .table import TABLE_CANDIDATES, TableDiagnosis, add_effect_table, diagnose_table
from .where import MANOEUVRES

__all__ = ["VOCABULARY", "TABLE_CANDIDATES", "MANOEUVRES", "LogDiagnosis", "TableDiagnosis", "AddResult",
           "diagnose_logs", "diagnose_table", "add_effect", "add_effect_table", "write_model", "write_log_report",
           "write_table_report"]
