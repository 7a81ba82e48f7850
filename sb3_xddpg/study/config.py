"""A study's settings (:class:`StudyConfig`) and each algorithm's training env and untrained model from them."""

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sb3_contrib import ARS
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.checks import check_int
from sb3_xddpg.study.episodes import EpisodeRecorder

PAPER_ALGORITHMS = ("GA", "XDDPG", "AEDDPG", "DDPG", "ARS")
"""The paper's algorithms: a study's default."""
ALGORITHMS = (*PAPER_ALGORITHMS, "XTD3", "AETD3", "TD3")
"""Every algorithm a study can run: the paper's and the TD3 counterparts of its gradient methods."""
HYBRIDS = ("XDDPG", "XTD3")
"""The GA + learner hybrids: the population's settings, several explorers and ``generation_freq``."""
EXPLORER_LEARNERS = ("AEDDPG", "AETD3")
"""The AE learners alone: several explorers."""
PLAIN_LEARNERS = ("DDPG", "TD3")
"""SB3's learners, with Gaussian action noise."""


@dataclass
class StudyConfig:
    """
    Settings of a study on one environment.

    :param env_id: Gymnasium env id
    :param budget: Environment steps per run (``learn(budget)``; all steps counted)
    :param seeds: One run per seed and algorithm
    :param algorithms: Subset of :data:`ALGORITHMS` (default: :data:`PAPER_ALGORITHMS`)
    :param out: Results folder
    :param label: Name of the env's folder (default: the env id, with the gamma when it is not 0.99)
    :param net_arch: Hidden layers of every actor and critic (the paper: DDPG's [400, 300])
    :param gamma: Discount factor of the gradient methods
    :param population_size: GA / X-DDPG population size (X-DDPG here and below: X-TD3 too; AE-DDPG, DDPG: their TD3s)
    :param n_eval_episodes: Episodes per scalar fitness (the paper: 5)
    :param generation_freq: X-DDPG explorer steps between generations
    :param genetic_updates_per_step: X-DDPG gradient steps per environment step of a generation
    :param n_champion_candidates: GA / X-DDPG individuals per generation that challenge the champion
    :param champion_eval_episodes: GA / X-DDPG held-out episodes per challenger (0: best scalar fitness ever)
    :param common_random_numbers: Whether GA / X-DDPG individuals of a generation play the same start states (None: default)
    :param n_explorers: Explorers (envs) of AE-DDPG and X-DDPG
    :param learning_starts: Steps before the gradient methods learn
    :param batch_size: Minibatch size of the gradient methods
    :param buffer_size: Replay capacity of the gradient methods
    :param ddpg_noise: Std of the Gaussian action noise of SB3's DDPG and TD3 (as in rl-baselines3-zoo)
    :param ars_n_delta: ARS perturbations per update
    :param ars_delta_std: ARS perturbation std
    :param ars_learning_rate: ARS step size
    :param evaluator: Population evaluator of GA / X-DDPG (``"in_process"``: each run on one core)
    :param eval_freq: Env steps between two learning-curve evaluations
    :param n_curve_episodes: Episodes per learning-curve evaluation
    :param n_distribution_episodes: Episodes per fitness distribution (the paper: 50)
    :param checkpoint_freq: Env steps between two checkpoints of a run in progress (0: none, an interrupted run restarts)
    :param algorithm_kwargs: Further constructor arguments per algorithm name, over those above
    :param verbose: 1 prints progress lines
    """

    env_id: str
    budget: int
    seeds: list[int]
    algorithms: list[str] = field(default_factory=lambda: list(PAPER_ALGORITHMS))
    out: str = "study_results"
    label: str | None = None
    net_arch: list[int] = field(default_factory=lambda: [400, 300])
    gamma: float = 0.99
    population_size: int = 10
    n_eval_episodes: int = 5
    generation_freq: int = 5_000
    genetic_updates_per_step: float = 0.0
    n_champion_candidates: int = 2
    champion_eval_episodes: int = 3
    common_random_numbers: bool | None = None
    n_explorers: int = 4
    learning_starts: int = 1_000
    batch_size: int = 256
    buffer_size: int = 1_000_000
    ddpg_noise: float = 0.1
    ars_n_delta: int = 8
    ars_delta_std: float = 0.05
    ars_learning_rate: float = 0.02
    evaluator: str = "in_process"
    eval_freq: int = 5_000
    n_curve_episodes: int = 5
    n_distribution_episodes: int = 50
    checkpoint_freq: int = 50_000
    algorithm_kwargs: dict[str, dict[str, Any]] = field(default_factory=dict)
    verbose: int = 1

    def __post_init__(self) -> None:
        unknown = set(self.algorithms) - set(ALGORITHMS)
        if unknown:
            raise ValueError(f"Unknown algorithms {sorted(unknown)}; choose from {ALGORITHMS}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1, got {self.budget}")
        if not self.seeds:
            raise ValueError("seeds must hold at least one seed")
        unknown = set(self.algorithm_kwargs) - set(ALGORITHMS)
        if unknown:
            raise ValueError(f"algorithm_kwargs names unknown algorithms {sorted(unknown)}; choose from {ALGORITHMS}")
        if self.checkpoint_freq < 0:
            raise ValueError(f"checkpoint_freq must be >= 0 (0: no checkpoints), got {self.checkpoint_freq}")
        if not isinstance(self.net_arch, list | tuple):
            raise ValueError(f"net_arch must be a list of hidden layer sizes (positive integers), got {self.net_arch!r}")
        for i, size in enumerate(self.net_arch):
            check_int(f"net_arch[{i}] (a hidden layer size)", size, low=1)

    @property
    def env_label(self) -> str:
        if self.label:
            return self.label
        return self.env_id if self.gamma == 0.99 else f"{self.env_id}_gamma{self.gamma:g}"

    def run_dir(self, algorithm: str, seed: int) -> str:
        return os.path.join(self.out, self.env_label, algorithm, f"seed_{seed}")


MODEL_CLASSES: dict[str, type[BaseAlgorithm]] = dict(
    GA=GA, XDDPG=XDDPG, AEDDPG=AEDDPG, DDPG=DDPG, ARS=ARS, XTD3=XTD3, AETD3=AETD3, TD3=TD3
)


def make_env(config: StudyConfig, algorithm: str, seed: int) -> Any:
    """
    :param config: The study settings
    :param algorithm: One of :data:`ALGORITHMS`
    :param seed: Seed of the env's episodes
    :return: The training env of ``algorithm``: ``n_explorers`` envs (a DummyVecEnv) for the AE learners and the
        hybrids, else one; each in an :class:`~sb3_xddpg.study.episodes.EpisodeRecorder`, for the checkpoints
    """
    n_envs = config.n_explorers if algorithm in HYBRIDS + EXPLORER_LEARNERS else 1
    return make_vec_env(config.env_id, n_envs=n_envs, seed=seed, wrapper_class=EpisodeRecorder)


def _gradient_kwargs(config: StudyConfig, seed: int) -> dict[str, Any]:
    """:return: The constructor arguments that every gradient method (AE learner, hybrid, SB3 learner) takes"""
    return dict(
        gamma=config.gamma,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        buffer_size=config.buffer_size,
        policy_kwargs=dict(net_arch=list(config.net_arch)),
        seed=seed,
        device="cpu",
    )


def _genetic_kwargs(config: StudyConfig) -> dict[str, Any]:
    """:return: The constructor arguments of the population that the GA and the hybrids take"""
    genetic: dict[str, Any] = dict(
        population_size=config.population_size,
        n_eval_episodes=config.n_eval_episodes,
        n_champion_candidates=config.n_champion_candidates,
        champion_eval_episodes=config.champion_eval_episodes,
        evaluator=config.evaluator,
    )
    if config.common_random_numbers is not None:
        genetic["common_random_numbers"] = config.common_random_numbers
    return genetic


def _env_model_kwargs(config: StudyConfig, algorithm: str, seed: int, env: Any) -> dict[str, Any]:
    """:return: The constructor arguments of ``algorithm`` (not the GA) from the study settings, before ``algorithm_kwargs``"""
    if algorithm in EXPLORER_LEARNERS:
        return _gradient_kwargs(config, seed)
    if algorithm in HYBRIDS:
        return dict(
            generation_freq=config.generation_freq,
            genetic_updates_per_step=config.genetic_updates_per_step,
            population_env=config.env_id,
            **_gradient_kwargs(config, seed),
            **_genetic_kwargs(config),
        )
    if algorithm in PLAIN_LEARNERS:
        assert env.action_space.shape is not None
        n_actions = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_actions), config.ddpg_noise * np.ones(n_actions))
        return dict(action_noise=noise, **_gradient_kwargs(config, seed))
    return dict(
        n_delta=config.ars_n_delta,
        delta_std=config.ars_delta_std,
        learning_rate=config.ars_learning_rate,
        seed=seed,
        device="cpu",
    )


def make_model(config: StudyConfig, algorithm: str, seed: int) -> BaseAlgorithm:
    """
    :param config: The study settings
    :param algorithm: One of :data:`ALGORITHMS`
    :param seed: Seed of the run
    :return: The untrained model, single-threaded
    """
    if algorithm not in MODEL_CLASSES:
        raise ValueError(f"Unknown algorithm {algorithm!r}; choose from {ALGORITHMS}")
    extra = config.algorithm_kwargs.get(algorithm, {})
    if algorithm == "GA":
        policy_kwargs = dict(net_arch=list(config.net_arch))
        ga_kwargs = dict(policy_kwargs=policy_kwargs, seed=seed, device="cpu", **_genetic_kwargs(config))
        return GA("MlpPolicy", config.env_id, **{**ga_kwargs, **extra})
    env = make_env(config, algorithm, seed)
    policy = "LinearPolicy" if algorithm == "ARS" else "MlpPolicy"
    return MODEL_CLASSES[algorithm](policy, env, **{**_env_model_kwargs(config, algorithm, seed, env), **extra})
