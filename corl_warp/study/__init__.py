"""The paper's experiments: waypoint missions on any model, zero-shot transfer to a deployment plant,
the reward-shaping, field and payload studies, and their report (docs/study.md).

- :mod:`corl_warp.study.fly`: :func:`fly` a policy over a pattern in N parallel worlds (start jitter,
  buoyancy draws, payload per run).
- :mod:`corl_warp.study.mission`: ``corl-warp mission``: checked inputs, per-segment metrics (CSV,
  JSON), trajectory logs, the top-view figure.
- :mod:`corl_warp.study.policy`: a policy file checked against the observation and the vehicle.
- :mod:`corl_warp.study.recipe`: the study's training recipe and plateau rule.
- :mod:`corl_warp.study.plateau`: train one cell to its plateau, resumably.
- :mod:`corl_warp.study.grid`: the study's cells, run resumably and concurrently.
- :mod:`corl_warp.study.stats`: medians and gains with hierarchical bootstrap intervals.
- :mod:`corl_warp.study.report`: ``report.md`` / ``report.html``; :mod:`corl_warp.study.plots`: figures.

Patterns, the live mission logic and the per-segment metric functions are :mod:`corl_warp.missions`
(the viewer uses them too). Names are imported lazily (torch and Warp are heavy).
"""

from __future__ import annotations

from .._lazy import lazy_names

_WHERE = {"fly": "fly", "FlightConfig": "fly", "Flight": "fly", "MissionSpec": "mission", "run_mission": "mission",
          "load_checked_policy": "policy", "Recipe": "recipe", "Plateau": "recipe", "CPU_RECIPE": "recipe",
          "GPU_RECIPE": "recipe", "train_config": "recipe", "train_to_plateau": "plateau", "Cell": "grid",
          "StudySettings": "grid", "run_study": "grid", "write_report": "report"}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
