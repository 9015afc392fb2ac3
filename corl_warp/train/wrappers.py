"""A VecEnv wrapper that calls a render hook every k steps (the live view of ``corl-warp train --view``).

The wrapper is the env to rsl-rl: every VecEnv attribute (``num_envs``, ``num_actions``,
``max_episode_length``, ``episode_length_buf`` read and assigned, ``device``, ``cfg``),
``get_observations`` and ``step`` go to the wrapped env, and any other attribute
(``episode_stats``, ``sim``, ...) is read from it. Training itself is unchanged.
"""

from __future__ import annotations

from typing import Callable

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

__all__ = ["RenderWrapper"]


class RenderWrapper(VecEnv):
    """``env`` whose ``step`` also calls ``render(env)`` after every ``every``-th step.

    Args:
        env: the rsl-rl ``VecEnv`` to wrap.
        render: called with the wrapped env (not the wrapper) after the step.
        every: [env steps] between calls (>= 1).
    """

    #: the render hook runs on the host: a rollout through the wrapper is never captured in a graph
    capturable = False

    def __init__(self, env: VecEnv, render: Callable[[VecEnv], None], every: int = 1) -> None:
        self.env = env
        self.render = render
        self.every = max(1, int(every))
        self.steps = 0  # env steps taken through the wrapper

    # -- VecEnv attributes, forwarded -------------------------------------------------------
    @property
    def num_envs(self) -> int:
        return self.env.num_envs

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    @property
    def max_episode_length(self):
        return self.env.max_episode_length

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value  # rsl-rl assigns it (learn(init_at_random_ep_len=True))

    @property
    def device(self):
        return self.env.device

    @property
    def cfg(self):
        return self.env.cfg

    def get_observations(self) -> TensorDict:
        return self.env.get_observations()

    def step(self, actions: torch.Tensor):
        out = self.env.step(actions)
        self.steps += 1
        if self.steps % self.every == 0:
            self.render(self.env)
        return out

    def __getattr__(self, name: str):
        # only reached for names the wrapper does not have itself
        if name == "env":  # not yet set (e.g. while unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.env, name)
