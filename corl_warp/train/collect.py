"""One PPO iteration's rollout, captured as a single CUDA graph on CUDA and run eagerly on the CPU.

:class:`Rollout` runs rsl-rl's collection (per step: ``alg.act``, ``env.step``,
``alg.process_env_step``; then ``alg.compute_returns``) over ``num_steps`` steps. Everything in it
stays on the device: the policy's sampling (torch's generator, registered with the graph), the
environment's Warp kernels (seeded from a counter in device memory, launched on torch's stream, so
torch's capture records them), the storage writes, the returns. What the logger reads per step
(the step's rewards, dones and ``extras["log"]``) is written into buffers that the runner hands to
rsl-rl's logger after the rollout (:meth:`Rollout.log_steps`), and non-finite outputs are flagged on
the device and checked once per iteration.

On CUDA the first ``warmup`` rollouts run eagerly on a side stream (lazy allocations, kernel loads,
the storage's first writes), the next one is captured and every later one replays the graph: one
launch for the whole rollout instead of thousands. The graph reads the networks' parameters and the
environment's buffers where they are, so it stays valid across updates and checkpoint loads (which
copy in place) for the life of the runner. If the capture fails, a warning says why, torch's generator is taken
out of the failed capture's mode (:func:`~corl_warp.train.graphs.recover_generator`) and the run goes
on with the same rollout run eagerly.
"""

from __future__ import annotations

import warnings

import torch
import warp as wp
from rsl_rl.utils import find_nonfinite, raise_if_nonfinite

from ..errors import first_line
from .graphs import recover_generator

__all__ = ["Rollout"]


class Rollout:
    """The rollout of one iteration of ``alg`` on ``env`` (see the module docstring).

    Args:
        alg: the PPO algorithm (rsl-rl's interface: ``act``, ``process_env_step``, ``compute_returns``).
        env: the VecEnv (its ``step`` must be capturable when ``cuda_graph``; :class:`~corl_warp.train.env.AUVPoseEnv` is).
        num_steps: steps per iteration.
        cuda_graph: capture on CUDA (None: when the device is CUDA).
        check_nonfinite: flag NaN or Inf in the environment's outputs (rsl-rl's check, once per iteration).
        warmup: eager rollouts before the capture.
    """

    def __init__(self, alg, env, num_steps: int, cuda_graph: bool | None = None, check_nonfinite: bool = True,
                 warmup: int = 2) -> None:
        self.alg, self.env, self.num_steps = alg, env, int(num_steps)
        self.check_nonfinite = bool(check_nonfinite)
        self.device = str(alg.device)
        on_cuda = self.device.startswith("cuda")
        self.cuda_graph = on_cuda if cuda_graph is None else bool(cuda_graph and on_cuda)
        self.warmup = int(warmup)
        self.calls = 0
        self.graph = None
        self._stream = torch.cuda.Stream(device=self.device) if self.cuda_graph else None
        self._steps: list[tuple] = []  # per step: (rewards, dones, {log key: value}), buffers of the last rollout
        self._nonfinite: dict[str, torch.Tensor] = {}
        self.failure: str | None = None  # why the capture failed, if it did (the rollouts then run eagerly)

    # -- the rollout --------------------------------------------------------------------------
    def _collect(self) -> None:
        alg, env = self.alg, self.env
        steps, nonfinite = [], {}
        obs = env.get_observations()
        for _ in range(self.num_steps):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            if self.check_nonfinite:
                for source, flag in find_nonfinite(obs, rewards, dones, extras).items():
                    nonfinite[source] = nonfinite[source] | flag if source in nonfinite else flag
            alg.process_env_step(obs, rewards, dones, extras)
            steps.append((rewards, dones, dict(extras.get("log", {}))))
        alg.compute_returns(obs)
        self._steps, self._nonfinite = steps, nonfinite

    def run(self) -> None:
        """Collect one iteration into the algorithm's storage (and its returns); raise ValueError, naming
        the output, if the environment returned NaN or Inf."""
        self.calls += 1
        with torch.inference_mode():
            if not self.cuda_graph:
                self._collect()
            elif self.graph is None and self.calls <= self.warmup:
                self._stream.wait_stream(torch.cuda.current_stream(self.device))
                with torch.cuda.stream(self._stream):
                    self._collect()
                torch.cuda.current_stream(self.device).wait_stream(self._stream)
            elif self.graph is None:
                try:
                    self._capture()
                except Exception as e:  # noqa: BLE001 - whatever stops the capture, the rollout still runs
                    self._capture_failed(e)
                    self._collect()
                else:
                    self.graph.replay()
            else:
                self.graph.replay()
        raise_if_nonfinite(self._nonfinite)

    def _capture_failed(self, error: Exception) -> None:
        """Say why the capture failed and run this and every later rollout of the run eagerly (the capture
        pass executed nothing; only the storage's write position moved)."""
        self.failure = f"{type(error).__name__}: {first_line(error)}"
        warnings.warn(f"the rollout could not be captured in a CUDA graph ({self.failure[:300]}); "
                      "training goes on with the same rollout run eagerly", RuntimeWarning, stacklevel=3)
        self.cuda_graph, self.graph = False, None
        recover_generator(self.device)
        self.alg.storage.clear()

    def _capture(self) -> None:
        torch.cuda.synchronize(self.device)
        graph = torch.cuda.CUDAGraph()
        with torch.inference_mode(False):
            graph.register_generator_state(torch.cuda.default_generators[torch.device(self.device).index or 0])
        ws = wp.stream_from_torch(self._stream)  # Warp's handle of the capture stream, made before the capture
        with torch.cuda.graph(graph, stream=self._stream, capture_error_mode="thread_local"):
            wp.capture_begin(device=self.device, stream=ws, external=True)
            try:
                self._collect()
            finally:
                wp.capture_end(device=self.device, stream=ws)
        self.alg.storage.clear()  # the capture pass wrote no data; its writes happen at each replay
        self.graph = graph

    # -- what the logger reads ------------------------------------------------------------------
    def log_steps(self, logger) -> None:
        """Hand the last rollout's steps to rsl-rl's logger, as its runner does after each step."""
        for rewards, dones, log in self._steps:
            logger.process_env_step(dones, {"log": log}, {"Training/mean_reward": rewards})

    def close(self) -> None:
        """Free the captured graph."""
        self.graph = None
        self._steps, self._nonfinite = [], {}

