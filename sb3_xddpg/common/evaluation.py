"""
Evaluation of a whole population: every individual plays several episodes, all environments step together and
the actions of all individuals come from one batched forward pass per step (:class:`StackedActor`).

An evaluation returns the episode returns (the scalar fitness is their mean) and, optionally, every transition,
which X-DDPG stores in the genetic memory of its replay buffer.
"""

import dataclasses
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.population import StackedActor

EnvFactory = Callable[[], gym.Env]


@dataclass
class ObservationNormalizer:
    """
    A frozen copy of a :class:`~stable_baselines3.common.vec_env.VecNormalize`'s observation statistics, so
    that the population sees observations normalized exactly as the learner does (picklable, for workers).

    :param mean: Running mean of the observations
    :param var: Running variance of the observations
    :param clip_obs: Clipping bound after normalization
    :param epsilon: Added to the variance before the square root
    """

    mean: np.ndarray
    var: np.ndarray
    clip_obs: float
    epsilon: float

    @classmethod
    def from_vec_normalize(cls, venv: VecNormalize | None) -> "ObservationNormalizer | None":
        """
        :param venv: The learner's VecNormalize wrapper, or None
        :return: A snapshot of its observation statistics; None when there is none or it does not normalize
            observations
        """
        if venv is None or not venv.norm_obs:
            return None
        if isinstance(venv.obs_rms, dict):
            raise ValueError("Dict observation spaces are not supported by the population evaluation")
        return cls(venv.obs_rms.mean.copy(), venv.obs_rms.var.copy(), float(venv.clip_obs), float(venv.epsilon))

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        normalized = (observations - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(normalized, -self.clip_obs, self.clip_obs).astype(np.float32)


@dataclass
class Transitions:
    """
    Transitions of many episodes as flat float32 arrays (one row per environment step).

    ``actions`` are the actor's outputs in [-1, 1] (what SB3 stores in a replay buffer), observations are the
    unnormalized ones, ``dones`` is termination or truncation and ``timeouts`` is truncation without
    termination (SB3's ``TimeLimit.truncated``). ``individuals`` says which individual produced each row.
    """

    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray
    individuals: np.ndarray

    def __len__(self) -> int:
        return len(self.rewards)

    @classmethod
    def concatenate(cls, parts: "list[Transitions]") -> "Transitions":
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls)))


@dataclass
class PopulationRollout:
    """
    Result of evaluating a population.

    :param returns: Undiscounted episode returns, shape ``(population_size, n_episodes)``
    :param lengths: Episode lengths, same shape
    :param transitions: Every transition, or None if they were not collected
    :param seconds: Wall-clock time the evaluation took
    """

    returns: np.ndarray
    lengths: np.ndarray
    transitions: Transitions | None
    seconds: float = 0.0

    @property
    def fitness(self) -> np.ndarray:
        """Scalar fitness: the mean return of each individual (NaN if any of its returns is NaN)."""
        return self.returns.mean(axis=1)

    @property
    def n_steps(self) -> int:
        """Environment steps the evaluation took."""
        return int(self.lengths.sum())


def rollout_population(
    envs: list[gym.Env],
    actor: StackedActor,
    population: th.Tensor,
    seeds: np.ndarray,
    normalizer: ObservationNormalizer | None = None,
    collect_transitions: bool = True,
) -> PopulationRollout:
    """
    Play one episode per ``(individual, episode)`` pair, all in lockstep, with deterministic actions.

    Environment ``i * n_episodes + j`` plays episode ``j`` of individual ``i``, reset with ``seeds[i, j]``; an
    environment that finished its episode is not stepped again. The actions of all individuals come from one
    forward pass per step.

    :param envs: At least ``population_size * n_episodes`` environments with the population's spaces
    :param actor: Stacked forward pass of the population's architecture
    :param population: ``(population_size, n_params)``
    :param seeds: Reset seeds, integer array of shape ``(population_size, n_episodes)``
    :param normalizer: Applied to observations before the forward pass (None: raw observations)
    :param collect_transitions: Whether to return the transitions
    :return: Returns, lengths and transitions
    """
    start = time.perf_counter()
    population_size, n_episodes = seeds.shape
    n_envs = population_size * n_episodes
    if len(envs) < n_envs:
        raise ValueError(f"rollout_population needs {n_envs} environments, got {len(envs)}")
    action_space = envs[0].action_space
    assert isinstance(action_space, spaces.Box)
    low, high = action_space.low.astype(np.float32), action_space.high.astype(np.float32)
    stacked = actor.stack(population)

    first = [envs[k].reset(seed=int(seed))[0] for k, seed in enumerate(seeds.reshape(-1))]
    observations = np.asarray(first, dtype=np.float32)
    next_observations = observations.copy()
    rewards = np.zeros(n_envs, dtype=np.float32)
    terminated = np.zeros(n_envs, dtype=bool)
    truncated = np.zeros(n_envs, dtype=bool)
    returns = np.zeros(n_envs, dtype=np.float64)
    lengths = np.zeros(n_envs, dtype=np.int64)
    active = np.ones(n_envs, dtype=bool)
    individual_of_env = np.repeat(np.arange(population_size), n_episodes)
    parts: list[Transitions] = []

    while active.any():
        inputs = observations if normalizer is None else normalizer(observations)
        scaled = actor.forward(stacked, inputs.reshape(population_size, n_episodes, *inputs.shape[1:]))
        scaled = scaled.reshape(n_envs, -1)
        env_actions = low + 0.5 * (scaled + 1.0) * (high - low)
        running = np.flatnonzero(active)
        for k in running:
            obs, reward, term, trunc, _ = envs[k].step(env_actions[k])
            next_observations[k] = obs
            rewards[k] = reward
            terminated[k] = term
            truncated[k] = trunc
        returns[running] += rewards[running]
        lengths[running] += 1
        done = terminated[running] | truncated[running]
        if collect_transitions:
            parts.append(
                Transitions(
                    observations[running].copy(),
                    next_observations[running].copy(),
                    scaled[running].astype(np.float32),
                    rewards[running].copy(),
                    done.astype(np.float32),
                    (truncated[running] & ~terminated[running]).astype(np.float32),
                    individual_of_env[running],
                )
            )
        observations[running] = next_observations[running]
        active[running[done]] = False

    transitions = Transitions.concatenate(parts) if collect_transitions else None
    return PopulationRollout(
        returns.reshape(population_size, n_episodes),
        lengths.reshape(population_size, n_episodes),
        transitions,
        time.perf_counter() - start,
    )


def population_env_factory(population_env: str | EnvFactory | None, training_env: VecEnv | None) -> EnvFactory:
    """
    How to build the environments the population is evaluated in.

    :param population_env: An env id for ``gym.make``, a function returning a new env, or None to rebuild the
        training env from its registered spec (wrappers that gymnasium cannot recreate, like SB3's Monitor, are
        left out)
    :param training_env: The algorithm's VecEnv, used when ``population_env`` is None
    :return: A function returning a new environment
    """
    if isinstance(population_env, str):
        env_id = population_env
        return lambda: gym.make(env_id)
    if population_env is not None:
        if not callable(population_env):
            raise ValueError(f"population_env must be an env id, a callable returning an env, or None; got {population_env!r}")
        return population_env
    spec = training_env.get_attr("spec", 0)[0] if training_env is not None else None
    if spec is None:
        raise ValueError(
            "population_env is None and the training env has no registered spec to rebuild it from: "
            "pass population_env=<env id or function returning a gymnasium.Env>"
        )
    wrappers = tuple(w for w in spec.additional_wrappers if w.kwargs is not None)
    kwargs = dict(spec.kwargs)
    if "render_mode" in kwargs:
        kwargs["render_mode"] = None  # evaluation never renders
    spec = dataclasses.replace(spec, additional_wrappers=wrappers, kwargs=kwargs)
    return lambda: gym.make(spec)


class PopulationEvaluator(ABC):
    """
    Evaluates a population: returns and, optionally, transitions of ``n_episodes`` episodes per individual.

    Implementations differ in where the episodes run; for the same population and seeds they return the same
    results.
    """

    @abstractmethod
    def evaluate(
        self,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None = None,
        collect_transitions: bool = True,
    ) -> PopulationRollout:
        """
        :param population: ``(population_size, n_params)``
        :param seeds: Reset seed of each episode, integer array of shape ``(population_size, n_episodes)``
        :param normalizer: Observation normalization to apply before the forward pass
        :param collect_transitions: Whether to return the transitions
        :return: The evaluation result
        """

    def close(self) -> None:
        """Release the evaluator's environments and workers."""


class InProcessEvaluator(PopulationEvaluator):
    """
    Evaluates the population in this process with one batched forward pass per step.

    Episodes run in waves of at most ``max_envs`` environments (whole individuals' episode blocks), so that
    estimating 50-episode distributions of many individuals does not create hundreds of environments at once.

    :param env_fn: Returns a new environment
    :param actor: Actor with the population's architecture
    :param max_envs: Upper bound on the number of environments alive at once
    """

    def __init__(self, env_fn: EnvFactory, actor: Actor, max_envs: int = 128) -> None:
        if max_envs < 1:
            raise ValueError(f"max_envs must be >= 1, got {max_envs}")
        self.env_fn = env_fn
        self.actor = StackedActor(actor)
        self.max_envs = max_envs
        self.envs: list[gym.Env] = []

    def _ensure_envs(self, n: int) -> None:
        while len(self.envs) < n:
            self.envs.append(self.env_fn())

    def evaluate(
        self,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None = None,
        collect_transitions: bool = True,
    ) -> PopulationRollout:
        start = time.perf_counter()
        population_size, n_episodes = seeds.shape
        per_wave = max(1, min(n_episodes, self.max_envs // population_size))
        self._ensure_envs(population_size * per_wave)
        waves = [
            rollout_population(self.envs, self.actor, population, seeds[:, j : j + per_wave], normalizer, collect_transitions)
            for j in range(0, n_episodes, per_wave)
        ]
        transitions = Transitions.concatenate([w.transitions for w in waves]) if collect_transitions else None  # type: ignore[misc]
        return PopulationRollout(
            np.concatenate([w.returns for w in waves], axis=1),
            np.concatenate([w.lengths for w in waves], axis=1),
            transitions,
            time.perf_counter() - start,
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()
        self.envs = []


# Where a population can be evaluated; "auto" picks the best available for the machine.
EVALUATOR_KINDS = ("auto", "in_process")


def check_evaluator_args(evaluator: str, n_eval_workers: int | None) -> None:
    """
    Validate the evaluator settings of an algorithm.

    :raises ValueError: naming the offending parameter and the allowed values
    """
    if evaluator not in EVALUATOR_KINDS:
        raise ValueError(f"evaluator must be one of {EVALUATOR_KINDS}, got {evaluator!r}")
    if n_eval_workers is not None and n_eval_workers < 1:
        raise ValueError(f"n_eval_workers must be >= 1 or None (one per CPU core), got {n_eval_workers}")


def make_evaluator(evaluator: str, env_fn: EnvFactory, actor: Actor, n_eval_workers: int | None = None) -> PopulationEvaluator:
    """
    Build the population evaluator an algorithm asked for.

    :param evaluator: One of :data:`EVALUATOR_KINDS`
    :param env_fn: Returns a new environment
    :param actor: Actor with the population's architecture
    :param n_eval_workers: Number of worker processes / Ray workers (None: one per CPU core)
    :return: The evaluator
    """
    check_evaluator_args(evaluator, n_eval_workers)
    return InProcessEvaluator(env_fn, actor)
