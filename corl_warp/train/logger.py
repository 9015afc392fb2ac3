"""rsl-rl 6's Logger with one printed line per iteration and the pose task's per-episode figures.

:class:`IterationLogger` writes what rsl-rl's Logger writes (TensorBoard: ``Training/*``,
``Loss/*``, ``Optimizer/*``, ``Model/*``, ``Performance/*`` and the env's ``extras["log"]`` keys),
plus ``Episode/success``, ``Episode/final_pos_err``, ``Episode/final_ori_err_deg``,
``Episode/fail_frac`` and ``Episode/control_effort`` from the env's ``episode_stats()`` (sums kept
on the device, read once per iteration). Instead of rsl-rl's block (still printed with
``verbose``) it prints one line per iteration, keeps each iteration's figures in ``history`` and
hands them to ``on_record``.
"""

from __future__ import annotations

import contextlib
import io
import math
import statistics
import time

import torch
from rsl_rl.utils import LogWriter
from rsl_rl.utils.logger import Logger

__all__ = ["IterationLogger", "EPISODE_SCALARS"]

#: the per-episode figures of ``AUVPoseEnv.episode_stats`` written as ``Episode/<name>``
EPISODE_SCALARS = ("success", "final_pos_err", "final_ori_err_deg", "fail_frac", "control_effort")
_NO_EPISODES = {"success": math.nan, "final_pos_err": math.nan, "final_ori_err_deg": math.nan,
                "fail_frac": math.nan, "nan_resets": 0}


def _mean(values) -> float:
    vals = [v.reshape(-1).float() if isinstance(v, torch.Tensor) else torch.tensor([float(v)]) for v in values]
    vals = [v for v in vals if v.numel()]
    if not vals:
        return math.nan
    return float(torch.cat([v.to(vals[0].device) for v in vals]).mean())  # one host synchronisation


def _fmt_eta(seconds: float) -> str:
    s = int(max(0.0, seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class IterationLogger(Logger):
    """rsl-rl's :class:`~rsl_rl.utils.logger.Logger` (same constructor arguments), and:

    Args:
        episode_stats: ``episode_stats(reset=True) -> dict`` of the episodes ended since the last
            call (``AUVPoseEnv.episode_stats``), or None.
        print_fn: prints the line of each iteration.
        verbose: print rsl-rl's block per iteration (and its set-up messages) too.
        on_record: ``on_record(record)`` after each iteration; ``record`` is the entry of ``history``.
    """

    def __init__(self, *args, episode_stats=None, print_fn=print, verbose: bool = False, on_record=None,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.episode_stats = episode_stats
        self.print_fn = print_fn
        self.verbose = verbose
        self.on_record = on_record
        self.history: list[dict] = []
        self._t0 = None

    def _quiet(self):
        return contextlib.nullcontext() if self.verbose else contextlib.redirect_stdout(io.StringIO())

    def init_logging_writer(self) -> None:
        with self._quiet():  # rsl-rl prints where it stores the git state
            super().init_logging_writer()
        self._t0 = time.time()

    def log(self, it: int, start_it: int, total_it: int, collect_time: float, learn_time: float, loss_dict: dict,
            stats_dict: dict, **kwargs) -> None:
        pick = lambda key: [e[key] for e in self.ep_extras if key in e]  # noqa: E731
        step_reward, pos_err = _mean(pick("Metrics/step_reward")), _mean(pick("Metrics/pos_err"))
        with self._quiet():
            super().log(it, start_it, total_it, collect_time, learn_time, loss_dict, stats_dict, **kwargs)
        ep = {**_NO_EPISODES, **(self.episode_stats(reset=True) if self.episode_stats is not None else {})}
        returns = self.step_buffers.get("Training/mean_reward", ())  # the last 100 episodes' returns
        rec = {
            "it": int(it),
            "step_reward": step_reward,
            "pos_err": pos_err,
            "success": ep["success"],
            "final_pos_err": ep["final_pos_err"],
            "final_ori_err_deg": ep["final_ori_err_deg"],
            "fail_frac": ep["fail_frac"],
            "nan_resets": ep["nan_resets"],
            "mean_return": statistics.mean(returns) if len(returns) else math.nan,
            "mean_episode_length": statistics.mean(self.length_buffer) if len(self.length_buffer) else math.nan,
            "collect_s": float(collect_time),
            "learn_s": float(learn_time),
            "learning_rate": float(stats_dict.get("Optimizer/learning_rate", math.nan)),
            "action_std": float(stats_dict.get("Model/mean_policy_std", math.nan)),
            "losses": {k: float(v) for k, v in loss_dict.items()},
        }
        # all processes' worlds (torchrun: gpu_world_size processes of num_envs worlds each, in step)
        rec["env_steps_per_s"] = (self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size
                                  / max(rec["collect_s"], 1e-9))
        if self.writer is not None:  # rsl-rl writes the per-step figures of extras["log"]; these are per episode
            for key in EPISODE_SCALARS:
                if key in ep and not math.isnan(ep[key]):
                    self.writer.add_scalar(f"Episode/{key}", ep[key], rec["it"])
        self.history.append(rec)
        if not self.disable_logs:
            self.print_fn(self._line(rec, start_it, total_it), flush=True)
        if self.on_record is not None:
            self.on_record(rec)

    def _line(self, rec: dict, start_it: int, total_it: int) -> str:
        done = rec["it"] + 1 - start_it
        elapsed = time.time() - (self._t0 or time.time())
        eta = elapsed / max(done, 1) * (total_it - start_it - done)
        it_s = rec["collect_s"] + rec["learn_s"]
        ok = "" if math.isnan(rec["success"]) else (f" | end {rec['final_pos_err']:.2f} m "
                                                    f"{rec['final_ori_err_deg']:.0f} deg, success {rec['success']:.0%}")
        return (f"it {rec['it'] + 1}/{total_it} | reward/step {rec['step_reward']:.3f} | "
                f"return {rec['mean_return']:.1f} | pos err {rec['pos_err']:.2f} m{ok} | "
                f"{it_s:.2f} s/it ({rec['env_steps_per_s'] / 1e3:.0f}k env-steps/s) | lr {rec['learning_rate']:.1e} | "
                f"eta {_fmt_eta(eta)}")

    def _close_tensorboard(self) -> None:
        if self.writer is not None and not isinstance(self.writer, LogWriter):
            self.writer.close()  # rsl-rl closes only its own LogWriters; flush TensorBoard's SummaryWriter too

    def stop_logging_writer(self) -> None:
        super().stop_logging_writer()
        self._close_tensorboard()

    def abort_logging_writer(self) -> None:
        super().abort_logging_writer()
        self._close_tensorboard()
