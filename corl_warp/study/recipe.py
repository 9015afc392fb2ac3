"""The study's training recipe: one TrainConfig per cell, and when its training ends.

The recipe is the CPU main job's (examples/train_sdm.py: the paper's PPO; observation
normalisation; initial action std 0.5; entropy bonus 0.005; unclipped value loss; the action-noise
cap falling over the second half of the planned iterations to 0.05), with what makes it hold
across drag models and reward sets (docs/study.md, "The training recipe"):

- **validation and the best policy**: over the last quarter of the planned iterations (and after),
  every ``validate_every`` iterations the policy is validated on held-out episodes of its own
  training model, drawn like the training episodes (buoyancy randomised in the training range)
  from a random stream the report's evaluation never uses; the cell's policy is the best validated
  one. Held-out success swings between checkpoints while the noise falls, so the last iterate
  alone is a draw from that swing;
- **training ends on a plateau**: at the planned end, if the last ``patience`` validations have not
  beaten the best before them by ``min_gain``, training stops; otherwise it goes on at the final
  action noise, validating, until they have or ``max_iterations`` is reached. A model that learns
  more slowly gets more iterations instead of being stopped where the schedule ends; the report
  states per cell whether a plateau ended it;
- **one reward size for every reward set**: the reward PPO sees is scaled so that its largest
  value per step is that of the main job's (3.0): the study's survey reward peaks at 32 per step,
  the tank sets at 2.4-3.0, and the critic's targets (returns of up to 1/(1 - gamma) = 100 steps of
  reward) then have one size for every reward set.

The tank sets keep the paper's four terms and get the main job's two position Gaussians on top
(1.0 exp(-||p / 3 m||^2), 0.5 exp(-||p / 0.2 m||^2)); the survey reward gets one wide term on top,
5 exp(-||p / 4 m||^2) (``SURVEY_SHAPING``): its own widest term, b1 = 2 m, is ~0 from spawns 3-5 m
away, where the heading gate alone pays for pointing at the goal without closing in.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import InputError
from ..train.config import MAIN_JOB_SHAPING, main_job_config

__all__ = ["Plateau", "Recipe", "CPU_RECIPE", "GPU_RECIPE", "REFERENCE_MAX_REWARD", "max_reward",
           "reward_overrides", "train_config", "success_tolerances", "training_model", "resolve_study_model",
           "STUDY_MODELS", "DR_NOMINAL", "DR_PAYLOAD", "PAYLOAD_MASS", "check_recipe", "SURVEY_SHAPING"]

#: the largest per-step reward of the main job's balanced reward with its shaping (MAIN_JOB_SHAPING):
#: every reward is scaled to it
REFERENCE_MAX_REWARD = 3.0
#: buoyancy randomisation (volume fraction, COB radius [m]): the paper's nominal range and its doubled
#: payload range
DR_NOMINAL = (0.01, 0.01)
DR_PAYLOAD = (0.02, 0.02)
PAYLOAD_MASS = 0.907  # [kg] the paper's payload, at the stern

#: drag models of the study by name -> model file (names ``assets/...`` are the shipped ones)
STUDY_MODELS = {"box": "assets/models/box.toml", "linear": "assets/models/linear_sysid.toml",
                "sdm": "assets/models/sdm.toml", "plant": "assets/models/plant.toml"}


@dataclass(frozen=True)
class Plateau:
    """When a cell's training ends (see the module docstring)."""

    validate_every: int = 50  # [iterations] between validations (also the checkpoint interval)
    episodes: int = 200  # held-out validation episodes on the training model
    patience: int = 3  # validations without improvement that make a plateau
    min_gain: float = 0.01  # [-] success improvement that counts


@dataclass(frozen=True)
class Recipe:
    """The training settings of every cell (see the module docstring)."""

    envs: int  # parallel worlds
    iterations: int  # planned PPO iterations: the action-noise schedule spans them
    max_iterations: int  # training goes on past the plan, at the final noise, until a plateau or this
    anneal_start: float = 0.5  # [-] fraction of the plan where the action-noise cap starts falling
    anneal_end: float = 1.0  # [-] ... and where it reaches final_std
    final_std: float = 0.05
    desired_kl: float = 0.02  # KL target of the adaptive learning rate (the main job's)
    validate_from: float = 0.75  # [-] fraction of the plan from which the policy is validated
    eval_episodes: int = 200  # the report's held-out evaluation (own model and plant)
    plateau: Plateau = field(default_factory=Plateau)

    def validates(self, it: int) -> bool:
        """Whether iteration ``it`` is validated: every ``validate_every``-th from ``validate_from`` of the
        plan on, on a grid through the plan's last iteration, and the last iteration allowed."""
        every, last_plan = self.plateau.validate_every, self.iterations - 1
        first = int(round(self.validate_from * self.iterations))
        return it in (last_plan, self.max_iterations - 1) or (first <= it < self.max_iterations
                                                             and (last_plan - it) % every == 0)


# CPU: 1024 worlds with the main job's 700-iteration plan and KL target of 0.02;
# a cell that has not plateaued by then trains on to at most 1100.
CPU_RECIPE = Recipe(envs=1024, iterations=700, max_iterations=1100, desired_kl=0.02, eval_episodes=200)
# GPU: the paper's 10,000 worlds; the 700-iteration plan with a KL target of 0.02 reached 90% held-out
# success at iterations 500-550 on an H100 (seeds 0-2, 17-23 s with the captured iteration; docs/performance.md)
GPU_RECIPE = Recipe(envs=10_000, iterations=700, max_iterations=1000, desired_kl=0.02, eval_episodes=500,
                    plateau=Plateau(validate_every=25, episodes=500))


def max_reward(spec) -> float:
    """The largest per-step value of a reward (a RewardSpec): the sum of its positive terms' weights
    (gaussian); lambda_p r_p's maximum plus 2 lambda_stable plus lambda_pw (survey: r_p <= 3 + lambda_q,
    r_stable <= 2)."""
    c = spec.coeffs
    if spec.kind == "gaussian":
        return sum(max(0.0, c[k]) for k in ("lambda_p", "lambda_q", "lambda_v", "lambda_a", "lambda_pw", "lambda_pf"))
    return (max(0.0, c["lambda_p"]) * (3.0 + c["lambda_q"]) + 2.0 * max(0.0, c["lambda_stable"])
            + max(0.0, c["lambda_pw"]))


#: the survey reward's wide position term in the study (see corl_warp.train.rewards and docs/study.md)
SURVEY_SHAPING = "lambda_pw=5.0,pw_scale=4.0"


def reward_overrides(reward: str) -> str:
    """The coefficient overrides of a reward set in the study: the main job's shaping (MAIN_JOB_SHAPING) for
    the tank sets, the wide position term (SURVEY_SHAPING) for survey."""
    from ..train.rewards import reward_spec

    return MAIN_JOB_SHAPING if reward_spec(reward).kind == "gaussian" else SURVEY_SHAPING


def success_tolerances(reward: str) -> dict:
    """The success rule a cell's held-out episodes use: the tank's 0.20 m and 25 deg; for the survey reward
    (no goal orientation; the field's arrival rule) 0.5 m and no orientation check."""
    from ..train.rewards import reward_spec

    if reward_spec(reward).kind == "survey":
        return {"success_pos": 0.5, "success_ori_deg": 180.0}
    return {"success_pos": 0.20, "success_ori_deg": 25.0}


def train_config(model: str, reward: str, seed: int, recipe: Recipe, out: str, device: str | None,
                 payload_range: bool = False):
    """The TrainConfig of one cell: model file ``model``, reward set ``reward``, ``seed``; the doubled buoyancy
    randomisation with ``payload_range``."""
    from ..train.rewards import reward_spec

    overrides = reward_overrides(reward)
    spec = reward_spec(reward, overrides)
    scale = REFERENCE_MAX_REWARD / max_reward(spec)
    vol, cob = DR_PAYLOAD if payload_range else DR_NOMINAL
    d = main_job_config()  # its networks, noise, entropy bonus and value loss; the recipe's schedule
    tol = success_tolerances(reward)
    return replace(
        d, model=str(model), iterations=int(recipe.iterations), out=str(out), device=device,
        save_interval=recipe.plateau.validate_every, export=False,  # the cell's policy is the best validated one
        env=replace(d.env, num_envs=int(recipe.envs), reward=reward, reward_overrides=overrides, reward_scale=scale,
                    seed=int(seed), dr_volume_frac=vol, dr_cob_radius=cob, **tol),
        policy=replace(d.policy, final_std=recipe.final_std, std_anneal_start=recipe.anneal_start,
                       std_anneal_end=recipe.anneal_end),
        ppo=replace(d.ppo, desired_kl=recipe.desired_kl))


def resolve_study_model(name: str) -> str:
    """A drag model's name (box | linear | sdm | plant) as its shipped file, or a file name unchanged."""
    return STUDY_MODELS.get(str(name), str(name))


def training_model(path: str):
    """The model in ``path`` (InputError naming the file and line if it does not load), an ``sdm`` effect
    of mode ``auto`` switched to its baked grid (the same SDM, 85-270x faster to evaluate;
    :func:`~corl_warp.effects.sdm.baked_for_training`)."""
    from ..assets import resolve_asset
    from ..effects.sdm import baked_for_training
    from ..model import load_model

    return baked_for_training(load_model(resolve_asset(resolve_study_model(path))))[0]


def check_recipe(recipe: Recipe) -> None:
    if recipe.envs < 1 or recipe.iterations < 2 or recipe.max_iterations < recipe.iterations:
        raise InputError(f"need envs >= 1, iterations >= 2 and max_iterations >= iterations (got {recipe.envs}, "
                         f"{recipe.iterations}, {recipe.max_iterations})")
    p = recipe.plateau
    if p.validate_every < 1 or p.episodes < 1 or p.patience < 1:
        raise InputError(f"need validate_every, episodes, patience >= 1 (got {p.validate_every}, {p.episodes}, "
                         f"{p.patience})")
    if not 0.0 <= recipe.validate_from <= 1.0:
        raise InputError(f"need 0 <= validate_from <= 1 (got {recipe.validate_from})")
    if not 0.0 <= recipe.anneal_start <= recipe.anneal_end <= 1.0:
        raise InputError(f"need 0 <= anneal_start <= anneal_end <= 1 (got {recipe.anneal_start}, {recipe.anneal_end})")
