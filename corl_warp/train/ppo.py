"""rsl-rl 6's PPO with what the pose task adds: an update that runs on the device alone (one CUDA graph
on CUDA), torch's fused Adam and a cap on the action std.

:class:`PosePPO` is named in rsl-rl's config as ``"corl_warp.train.ppo:PosePPO"``
(:func:`~corl_warp.train.config.ppo_train_cfg`).

- The update is rsl-rl's PPO update (its mini-batch generator, actor and critic calls, clipped
  surrogate, value loss, entropy bonus, gradient-norm clips and adaptive-KL learning rate), with
  the learning rate kept in a device tensor and the losses summed on the device, so that nothing in
  it waits for the host: with ``cuda_graph`` (default on CUDA) all epochs and mini-batches of an
  iteration are captured once in a CUDA graph (rsl-rl's ``CudaGraphCallable``) and replayed; otherwise,
  and on the CPU, the same code runs eagerly and gives rsl-rl's own update
  (``tests/test_train_rsl_rl.py``). The mini-batch permutation is rsl-rl's ``randperm`` drawn before
  the graph runs, into a buffer the graph reads (CUDA computes a small randperm on the host, which a
  graph cannot record); ``tests/test_capture_ready.py`` checks on the CPU that the captured code reads
  nothing back to the host. A capture that fails anyway is reported in a warning and the update runs
  eagerly from then on, torch's generator taken out of the failed capture's mode
  (:func:`~corl_warp.train.graphs.recover_generator`).
  rsl-rl's RND and symmetry extensions and recurrent models use rsl-rl's update as it is.

- ``fused_adam`` (default: on CUDA): the same Adam update rule as torch's fused kernel, one launch
  per optimizer step, where the default steps each parameter tensor from the host (about 0.8 ms per
  mini-batch at 10,000 worlds on an H100, torch profiler).
- ``parallel_critic`` (default: on the CPU where a core is free): actor and critic share no
  parameter, so each network's gradient is the backward of its own terms of the loss; the critic's
  forward, value loss and backward run on a second thread while the actor's run on the caller's,
  then the two gradient clips and one optimizer step: bit for bit rsl-rl's update (``tests/test_train_rsl_rl.py``).
- ``std_cap``: from update ``round(start * updates)`` on, the actor's learned std is clamped after
  each update to a bound falling linearly from its value then to ``final_std`` at update
  ``round(end * updates)`` (see :class:`~corl_warp.train.config.PolicyConfig`). The cap's clock
  (updates run, the std it started from) is saved in the checkpoint and restored on resume, so a
  resumed run continues the schedule where it stopped.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import warnings

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.utils import CudaGraphCallable

from ..errors import InputError, first_line
from .graphs import recover_generator

__all__ = ["PosePPO", "std_cap_bound"]


def std_cap_bound(k: int, first: int, last: int, start_value: float, final_std: float) -> float:
    """The std bound after update ``k`` (``k >= first``): linear from ``start_value`` (reached after
    update ``first - 1``) to ``final_std`` at update ``last``, constant after it."""
    frac = 1.0 if last <= first else min(1.0, (k - first + 1) / (last - first + 1))
    return start_value + frac * (final_std - start_value)


def spare_cores() -> bool:
    """Whether this process may use twice as many CPU cores as torch's intra-op threads (the critic's share
    of the update on a second thread then has a core of its own)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return cores >= 2 * torch.get_num_threads()


def _with_grad_mode(enabled: bool, fn):
    """``fn`` run under the caller's grad mode (a thread-local setting) on another thread."""
    def run(*args):
        with torch.set_grad_enabled(enabled):
            return fn(*args)
    return run


class PosePPO(PPO):
    """rsl-rl's :class:`~rsl_rl.algorithms.PPO` with optional fused Adam and action-std cap.

    Args (besides PPO's):
        fused_adam: torch's fused Adam instead of the default one (None: on CUDA). Only rsl-rl's
            ``optimizer="adam"`` is swapped.
        std_cap: None, or ``{"final_std", "start", "end", "updates"}`` (fractions of ``updates``,
            the number of updates the schedule spans).
        cuda_graph: capture the update in a CUDA graph (needs CUDA and a capturable optimizer; None:
            on one CUDA device with feed-forward PPO and Adam/AdamW; multi-GPU runs stay eager unless
            asked, their NCCL all-reduces inside a graph being untested).
        parallel_critic: on the CPU, the critic's share of each mini-batch step (forward, value loss,
            backward) on a second thread beside the actor's: the same numbers, the update in about two
            thirds of the time where a core is free (docs/performance.md). None: on with feed-forward
            PPO on the CPU in one process, where there are at least twice as many cores as torch threads.
    """

    def __init__(self, actor, critic, storage, *, fused_adam: bool | None = None, std_cap: dict | None = None,
                 cuda_graph: bool | None = None, parallel_critic: bool | None = None, **kwargs) -> None:
        super().__init__(actor, critic, storage, **kwargs)
        on_cuda = str(self.device).startswith("cuda")
        if fused_adam is None:
            fused_adam = on_cuda
        self.fused_adam = bool(fused_adam) and type(self.optimizer) is torch.optim.Adam
        if self.fused_adam:
            groups = [{k: v for k, v in g.items() if k not in ("fused", "foreach")} for g in self.optimizer.param_groups]
            self.optimizer = torch.optim.Adam(groups, fused=True)
        # the update of this class (device-only) serves plain feed-forward PPO; the rest is rsl-rl's own
        self.device_update = not (self.rnd or self.symmetry or self.actor.is_recurrent or self.critic.is_recurrent)
        can_capture = on_cuda and self.device_update and all("capturable" in g for g in self.optimizer.param_groups)
        if cuda_graph is None:  # on where it can be and was tested: one GPU (NCCL inside a graph is untested here)
            cuda_graph = can_capture and not self.is_multi_gpu
        if cuda_graph and not can_capture:
            raise InputError("cuda_graph needs a CUDA device, a capturable optimizer (adam, adamw) and "
                             "feed-forward PPO without RND or symmetry")
        self.cuda_graph = bool(cuda_graph)
        if parallel_critic is None:
            parallel_critic = not on_cuda and self.device_update and not self.is_multi_gpu and spare_cores()
        if parallel_critic and (on_cuda or not self.device_update):
            raise InputError("parallel_critic is for the CPU update of feed-forward PPO")
        self._critic_thread = (cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="ppo-critic")
                               if parallel_critic else None)
        # the learning rate of the adaptive schedule, on the device (float64: the same numbers as rsl-rl's float)
        self._lr = torch.tensor(float(self.learning_rate), dtype=torch.float64, device=self.device)
        self._lr_opt = None  # the optimizer's tensor learning rate when captured (float32, updated in the graph)
        self._update_graph = None
        self._advantages = None  # the advantages' buffer (compute_returns)
        self._order = None  # the mini-batch permutation's buffer (_draw_order)
        if self.cuda_graph:
            self._capturable_optimizer()
        self.num_updates = 0  # updates run by this object (the std cap's clock)
        self._cap = None
        if std_cap:
            self._std_name, self._std_param = self._std_parameter()
            n = int(std_cap["updates"])
            first = int(round(float(std_cap["start"]) * n))
            last = max(first, min(n, int(round(float(std_cap["end"]) * n))) - 1)
            self._cap = {"first": first, "last": last, "final": float(std_cap["final_std"]), "from": None}

    def _std_parameter(self):
        dist = getattr(self.get_policy(), "distribution", None)
        for name in ("std_param", "log_std_param"):
            if dist is not None and hasattr(dist, name):
                return name, getattr(dist, name)
        raise InputError("the action-std cap (policy.final_std) needs the actor's GaussianDistribution "
                         "(std_param or log_std_param)")

    # -- the update ----------------------------------------------------------------------------
    def _capturable_optimizer(self) -> None:
        """The optimizer's learning rate as a device tensor and its steps counted on the device, so that
        its step can be captured (as rsl-rl's SAC configures its optimizers for its CUDA graphs)."""
        self._lr_opt = self._lr.to(torch.float32)
        for g in self.optimizer.param_groups:
            g["capturable"] = True
            g["lr"] = self._lr_opt
        for state in self.optimizer.state.values():
            if "step" in state:
                state["step"] = state["step"].to(self.device)

    def _set_learning_rate(self) -> None:
        if self._lr_opt is not None:
            self._lr_opt.copy_(self._lr)  # in the graph
        else:
            lr = float(self._lr)  # eager: rsl-rl's float (a host read)
            for g in self.optimizer.param_groups:
                g["lr"] = lr

    def _adapt_learning_rate(self, kl_mean: torch.Tensor) -> None:
        """rsl-rl's adaptive schedule on the device: divide by 1.5 (at least 1e-5) where the KL is above twice
        its target, multiply by 1.5 (at most 1e-2) where it is below half of it (and positive)."""
        high = kl_mean > self.desired_kl * 2.0
        low = (kl_mean < self.desired_kl / 2.0) & (kl_mean > 0.0)
        lr = self._lr
        new = torch.where(high, torch.clamp(lr / 1.5, min=1e-5), torch.where(low, torch.clamp(lr * 1.5, max=1e-2), lr))
        self._lr.copy_(new)
        self._set_learning_rate()

    def _actor_part(self, batch, adaptive: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's share of a mini-batch step: its forward, the adaptive learning rate, the clipped
        surrogate and entropy bonus, and their backward."""
        with torch.amp.autocast(device_type=torch.device(self.device).type, enabled=self.use_mixed_precision,
                                dtype=torch.bfloat16):
            self.actor(batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[0],
                       stochastic_output=True)
            log_prob = self.actor.get_output_log_prob(batch.actions)
            params = self.actor.output_distribution_params
            entropy = self.actor.output_entropy
            if adaptive:
                with torch.inference_mode():
                    kl_mean = torch.mean(self.actor.get_kl_divergence(batch.old_distribution_params, params))
                    if self.is_multi_gpu:
                        torch.distributed.all_reduce(kl_mean, op=torch.distributed.ReduceOp.SUM)
                        kl_mean /= self.gpu_world_size
                    self._adapt_learning_rate(kl_mean)  # every rank the same, from the same mean
            ratio = torch.exp(log_prob - batch.old_actions_log_prob.squeeze(-1))
            adv = batch.advantages.squeeze(-1)
            surrogate_loss = torch.max(-adv * ratio,
                                       -adv * torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
            entropy_loss = -entropy.mean()
            loss = surrogate_loss + self.entropy_coef * entropy_loss
        loss.backward()
        return surrogate_loss, entropy_loss

    def _critic_part(self, batch) -> torch.Tensor:
        """The critic's share: its forward, the value loss and its backward."""
        with torch.amp.autocast(device_type=torch.device(self.device).type, enabled=self.use_mixed_precision,
                                dtype=torch.bfloat16):
            values = self.critic(batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[1])
            if self.use_clipped_value_loss:
                clipped = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                value_loss = torch.max((values - batch.returns).pow(2), (clipped - batch.returns).pow(2)).mean()
            else:
                value_loss = (batch.returns - values).pow(2).mean()
            loss = self.value_loss_coef * value_loss
        loss.backward()
        return value_loss

    def _run_updates(self) -> dict[str, torch.Tensor]:
        """All epochs and mini-batches of one update, on the device; the summed losses (tensors).

        The loss is rsl-rl's sum of the surrogate, value and entropy terms; the actor's terms and the
        critic's share no parameter, so each network's gradient is the backward of its own terms (the
        same numbers as the sum's backward). With ``parallel_critic`` the critic's share runs on a second
        CPU thread beside the actor's."""
        totals = {key: torch.zeros((), device=self.device) for key in ("value", "surrogate", "entropy")}
        adaptive = self.desired_kl is not None and self.schedule == "adaptive"
        for batch in self._mini_batches():
            if self.normalize_advantage_per_mini_batch and batch.advantages.numel() > 1:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
            self.optimizer.zero_grad()
            if self._critic_thread is not None:
                critic = self._critic_thread.submit(_with_grad_mode(torch.is_grad_enabled(), self._critic_part), batch)
                surrogate_loss, entropy_loss = self._actor_part(batch, adaptive)
                value_loss = critic.result()
            else:
                surrogate_loss, entropy_loss = self._actor_part(batch, adaptive)
                value_loss = self._critic_part(batch)
            if self.is_multi_gpu:  # the gradients averaged over the ranks before they are clipped
                self.reduce_parameters()
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            for key, v in (("value", value_loss), ("surrogate", surrogate_loss), ("entropy", entropy_loss)):
                totals[key] = totals[key] + v.detach().float()
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        totals["std"] = self.actor.output_std.mean().detach().float()  # the std this update used
        return totals

    def _draw_order(self) -> None:
        """rsl-rl's mini-batch permutation (its ``randperm`` call, on the default generator) drawn into one
        buffer, outside any capture: on CUDA a randperm of fewer than 30,000 elements is computed on the host
        and copied, which a CUDA graph cannot record; the captured update reads the buffer."""
        st = self.storage
        n = st.num_envs * st.num_transitions_per_env
        if self._order is None or self._order.numel() != n:
            with torch.inference_mode(False):
                self._order = torch.empty(n, dtype=torch.long, device=self.device)
        torch.randperm(n, device=self.device, out=self._order)

    def _mini_batches(self):
        """rsl-rl's ``mini_batch_generator`` (flat, shuffled mini-batches for ``num_learning_epochs`` epochs)
        over the permutation in ``self._order``: the same batches as rsl-rl's after the same seed."""
        st, m = self.storage, self.num_mini_batches
        n = self._order.numel()
        if not 1 <= m <= n:
            raise InputError(f"num_mini_batches must be between 1 and the rollout batch size {n}, got {m}")
        flat = {k: getattr(st, k).flatten(0, 1)
                for k in ("observations", "actions", "values", "returns", "actions_log_prob", "advantages")}
        dist = tuple(p.flatten(0, 1) for p in st.distribution_params)
        for _ in range(self.num_learning_epochs):
            for i in range(m):
                idx = self._order[i * n // m:(i + 1) * n // m]
                yield st.Batch(observations=flat["observations"][idx], actions=flat["actions"][idx],
                               values=flat["values"][idx], advantages=flat["advantages"][idx],
                               returns=flat["returns"][idx], old_actions_log_prob=flat["actions_log_prob"][idx],
                               old_distribution_params=tuple(p[idx] for p in dist))

    def _device_update(self) -> tuple[dict[str, float], dict[str, float]]:
        totals = None
        self._draw_order()
        if self.cuda_graph:
            if self._update_graph is None:
                self._update_graph = CudaGraphCallable(self._run_updates, self.device)
            try:
                totals = self._update_graph()
            except Exception as e:  # noqa: BLE001
                if self._update_graph.graph is None:  # an eager warm-up call failed: a real error
                    raise
                # the capture failed (it executed nothing): this and every later update run eagerly
                warnings.warn(f"the PPO update could not be captured in a CUDA graph ({type(e).__name__}: "
                              f"{first_line(e)[:300]}); training goes on with the same update run eagerly",
                              RuntimeWarning, stacklevel=2)
                self.cuda_graph, self._update_graph = False, None
                recover_generator(self.device)
        if totals is None:
            totals = self._run_updates()
        keys = list(totals)
        read = torch.stack([*(totals[k].double() for k in keys), self._lr]).tolist()  # the one host read
        values = dict(zip(keys, read))
        n = self.num_learning_epochs * self.num_mini_batches
        self.learning_rate = read[-1]
        self.storage.clear()
        losses = {k: values[k] / n for k in ("value", "surrogate", "entropy")}
        return losses, {"Optimizer/learning_rate": self.learning_rate, "Model/mean_policy_std": values["std"]}

    def compute_returns(self, obs) -> None:
        """rsl-rl's returns and advantages, the advantages kept in one buffer (the captured update reads it
        where the captured rollout writes it)."""
        super().compute_returns(obs)
        st = self.storage
        if self._advantages is None or self._advantages.shape != st.advantages.shape:
            with torch.inference_mode(False):
                self._advantages = torch.zeros_like(st.advantages)
        self._advantages.copy_(st.advantages)
        st.advantages = self._advantages

    def release_cuda_graphs(self) -> None:
        """Drop the captured update (the runner calls this when a run ends)."""
        self._update_graph = None

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        """The PPO update (see the module docstring), then the std cap (the stats report the std the update used)."""
        out = self._device_update() if self.device_update else super().update()
        k = self.num_updates
        self.num_updates += 1
        cap = self._cap
        if cap is not None and k >= cap["first"]:
            with torch.no_grad():
                log = self._std_name == "log_std_param"
                std = self._std_param.exp() if log else self._std_param
                if cap["from"] is None:
                    cap["from"] = float(std.max())
                bound = std_cap_bound(k, cap["first"], cap["last"], cap["from"], cap["final"])
                self._std_param.clamp_(max=math.log(bound) if log else bound)
        return out

    def save(self) -> dict:
        """rsl-rl's checkpoint dict plus the std cap's clock (plain numbers: loads with weights_only)."""
        saved = super().save()
        for g in saved["optimizer_state_dict"]["param_groups"]:  # plain numbers: a checkpoint resumes anywhere
            g["lr"] = float(g["lr"])
            if "capturable" in g:
                g["capturable"] = False
        saved["std_cap_clock"] = {"updates": int(self.num_updates),
                                  "from": None if self._cap is None else self._cap["from"]}
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl-rl's load; the optimizer stays fused when it is (a checkpoint carries its own flag); the std
        cap's clock continues from the checkpoint's."""
        iteration = super().load(loaded_dict, load_cfg, strict)
        clock = loaded_dict.get("std_cap_clock")
        if clock is not None:
            self.num_updates = int(clock["updates"])
            if self._cap is not None:
                self._cap["from"] = clock["from"]
        if self.fused_adam:
            for g in self.optimizer.param_groups:
                g["foreach"], g["fused"] = None, True
        self._lr.fill_(float(self.optimizer.param_groups[0]["lr"]))
        self.learning_rate = float(self._lr)
        self._update_graph = None
        if self.cuda_graph:
            self._capturable_optimizer()
        return iteration
