"""Train one cell until its held-out success plateaus (:mod:`corl_warp.study.recipe`), resumably.

Folder ``out`` (the TrainConfig's): rsl-rl's checkpoints ``model_<it>.pt`` (every
``validate_every`` iterations), ``val/policy_<it>.pt`` (the policy validated at iteration ``it``),
``val.json`` (the validations so far), and, once training has ended, ``plateau.json`` and
``policy.pt`` (the best validated policy). A run that was stopped resumes from the latest
checkpoint, with the validations made so far; a finished one is not trained again.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

from ..io.atomic import atomic_path, atomic_write_text
from .recipe import Plateau, Recipe

__all__ = ["train_to_plateau", "plateaued", "latest_checkpoint"]

_CKPT = re.compile(r"^model_(\d+)\.pt$")


def latest_checkpoint(out: Path) -> tuple[Path | None, int]:
    """The checkpoint of the latest iteration in ``out`` and that iteration (-1 when none)."""
    best, it = None, -1
    for p in Path(out).glob("model_*.pt"):
        m = _CKPT.match(p.name)
        if m and int(m.group(1)) > it:
            best, it = p, int(m.group(1))
    return best, it


def plateaued(successes: list[float], plateau: Plateau) -> bool:
    """Whether the last ``patience`` validations did not beat the best before them by ``min_gain`` (or
    the last two were both perfect)."""
    if len(successes) >= 2 and min(successes[-2:]) >= 1.0:
        return True
    k = plateau.patience
    if len(successes) <= k:
        return False
    return max(successes[-k:]) < max(successes[:-k]) + plateau.min_gain


def _load_vals(path: Path) -> list[dict]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return []


def train_to_plateau(cfg, recipe: Recipe, model, eval_kwargs: dict, print_fn=print) -> dict:
    """Train ``cfg`` (a TrainConfig whose ``iterations`` is the plan) on ``model``, validating with
    :func:`corl_warp.train.evaluate.evaluate` on ``model`` (``eval_kwargs``: EvalConfig fields besides policy
    and model), until the plan's end and a plateau, or ``recipe.max_iterations``. Returns (and writes)
    plateau.json."""
    from ..train.evaluate import EvalConfig, evaluate
    from ..train.policy import load_policy
    from ..train.runner import train

    out = Path(cfg.out)
    done = out / "plateau.json"
    if done.is_file():
        return json.loads(done.read_text())
    out.mkdir(parents=True, exist_ok=True)
    (out / "val").mkdir(exist_ok=True)
    vals_path = out / "val.json"
    vals = _load_vals(vals_path)
    plateau, plan, most = recipe.plateau, int(cfg.iterations), int(recipe.max_iterations)

    def validate(runner, it: int) -> None:
        name = f"policy_{it}.pt"
        with atomic_path(out / "val" / name) as tmp:
            runner.export_policy_to_jit(str(tmp.parent), tmp.name)
        device = runner.device
        rep = evaluate(EvalConfig(policy=str(out / "val" / name), model="<training model>", device=device,
                                  **eval_kwargs), model=model, policy=load_policy(out / "val" / name, device))
        vals[:] = [v for v in vals if v["it"] != it] + [{"it": it, "success": rep["success_rate"],
                                                         "return": rep["episode_return"]["mean"]}]
        vals.sort(key=lambda v: v["it"])
        atomic_write_text(vals_path, json.dumps(vals, indent=1) + "\n")
        print_fn(f"validation at iteration {it}: held-out success {rep['success_rate']:.1%} "
                 f"({rep['successes']}/{rep['episodes']})")

    def finished(last_it: int) -> str | None:
        if last_it >= most - 1:
            return "budget"
        if last_it >= plan - 1 and vals and vals[-1]["it"] >= plan - 1 and plateaued([v["success"] for v in vals], plateau):
            return "plateau"
        return None

    def on_iteration(runner, rec) -> bool:
        it = int(rec["it"])
        if recipe.validates(it):
            validate(runner, it)
        return finished(it) is not None

    while finished(latest_checkpoint(out)[1]) is None:
        ckpt, _ = latest_checkpoint(out)
        res = train(replace(cfg, resume=str(ckpt) if ckpt is not None else None), model=model, print_fn=print_fn,
                    on_iteration=on_iteration)
        if res.interrupted:
            raise KeyboardInterrupt
    last_it = latest_checkpoint(out)[1]
    if not vals:
        raise RuntimeError(f"{out}: training ended without a validation")
    succ = [v["success"] for v in vals]
    best = max(range(len(vals)), key=lambda i: (succ[i], vals[i]["it"]))  # ties: the later, longer-trained one
    shutil.copyfile(out / "val" / f"policy_{vals[best]['it']}.pt", out / "policy.pt")
    doc = {"best_iteration": vals[best]["it"], "best_success": succ[best], "iterations_run": last_it + 1,
           "planned": plan, "budget": most, "plateau": plateaued(succ, plateau), "stopped_by": finished(last_it),
           "validations": vals, "validation_episodes": eval_kwargs.get("episodes")}
    atomic_write_text(done, json.dumps(doc, indent=1) + "\n")
    return doc
