"""
Evaluation of a whole population: every individual plays several episodes, all environments step together and
the actions of all individuals come from one batched forward pass per step (:class:`StackedActor`).

An evaluation returns the episode returns (the scalar fitness is their mean) and, optionally, every transition,
which X-DDPG stores in the genetic memory of its replay buffer.
"""

import dataclasses
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.checks import check_float, check_int
from sb3_xddpg.common.observations import (
    Observations,
    concatenate_observations,
    empty_observations,
    index_observations,
    map_observations,
    stack_observations,
)
from sb3_xddpg.common.population import StackedActor
from sb3_xddpg.common.population_env import EnvFactory


@dataclass
class ObservationNormalizer:
    """
    A frozen copy of a :class:`~stable_baselines3.common.vec_env.VecNormalize`'s observation statistics, so
    that the population sees observations normalized exactly as the learner does (picklable, for workers).

    :param mean: Running mean of the observations (for a Dict space: of each normalized key)
    :param var: Running variance of the observations (same)
    :param clip_obs: Clipping bound after normalization
    :param epsilon: Added to the variance before the square root
    """

    mean: np.ndarray | dict[str, np.ndarray]
    var: np.ndarray | dict[str, np.ndarray]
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
            mean = {key: rms.mean.copy() for key, rms in venv.obs_rms.items()}
            var = {key: rms.var.copy() for key, rms in venv.obs_rms.items()}
            return cls(mean, var, float(venv.clip_obs), float(venv.epsilon))
        return cls(venv.obs_rms.mean.copy(), venv.obs_rms.var.copy(), float(venv.clip_obs), float(venv.epsilon))

    def _normalize(self, observations: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        normalized = (observations - mean) / np.sqrt(var + self.epsilon)
        return np.clip(normalized, -self.clip_obs, self.clip_obs).astype(np.float32)

    def __call__(self, observations: Observations) -> Observations:
        if isinstance(self.mean, dict):
            assert isinstance(observations, dict) and isinstance(self.var, dict)
            # VecNormalize normalizes its norm_obs_keys (the keys it has statistics of) and leaves the others.
            return {
                key: self._normalize(value, self.mean[key], self.var[key]) if key in self.mean else value
                for key, value in observations.items()
            }
        assert isinstance(observations, np.ndarray) and isinstance(self.var, np.ndarray)
        return self._normalize(observations, self.mean, self.var)


@dataclass
class Transitions:
    """
    Transitions of many episodes as flat arrays (one row per environment step).

    ``actions`` are the actor's outputs in [-1, 1] (what SB3 stores in a replay buffer), observations are the
    unnormalized ones, in their space's type (a dict of arrays for a Dict space), ``dones`` is termination or
    truncation and ``timeouts`` is truncation without termination (SB3's ``TimeLimit.truncated``).
    ``individuals`` says which individual produced each row.
    """

    observations: Observations
    next_observations: Observations
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray
    individuals: np.ndarray

    def __len__(self) -> int:
        return len(self.rewards)

    def take(self, rows: np.ndarray) -> "Transitions":
        """:return: The transitions at ``rows`` (integer indices), in that order"""
        return Transitions(*(index_observations(getattr(self, f.name), rows) for f in dataclasses.fields(self)))

    @classmethod
    def concatenate(cls, parts: "list[Transitions]") -> "Transitions":
        return cls(*(concatenate_observations([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls)))


class IndividualEvaluationError(RuntimeError):
    """
    An environment raised while it played an episode of one individual.

    :param individual: Row of the evaluated population whose episode failed
    :param seed: Reset seed of that episode
    :param error: What the environment raised (also the ``__cause__``)
    """

    def __init__(self, individual: int, seed: int, error: BaseException) -> None:
        super().__init__(f"individual {individual} (episode reset with seed {seed}): {type(error).__name__}: {error}")
        self.individual = individual
        self.seed = seed
        self.error = error

    def __reduce__(self):
        # Picklable with its fields, so that a worker can send it back as it is.
        return type(self), (self.individual, self.seed, self.error)


@dataclass
class PopulationRollout:
    """
    Result of evaluating a population.

    :param returns: Undiscounted episode returns, shape ``(population_size, n_episodes)``
    :param lengths: Episode lengths, same shape
    :param transitions: Every transition, or None if they were not collected
    :param seconds: Wall-clock time the evaluation took
    :param n_cut: Episodes the evaluation's ``max_episode_steps`` truncated (the environment had not ended them)
    """

    returns: np.ndarray
    lengths: np.ndarray
    transitions: Transitions | None
    seconds: float = 0.0
    n_cut: int = 0

    @property
    def fitness(self) -> np.ndarray:
        """Scalar fitness: the mean return of each individual (NaN if any of its returns is NaN)."""
        return self.returns.mean(axis=1)

    @property
    def n_steps(self) -> int:
        """Environment steps the evaluation took."""
        return int(self.lengths.sum())


class _StepRecord:
    """
    What every environment saw at every step of a lockstep rollout, in arrays with a leading time axis that
    double in length when full (the number of steps is not known in advance). Rows of environments that are
    not running stay zero; ``running[t, k]`` says which rows are real.
    """

    def __init__(self, n_envs: int, observation_space: spaces.Space, action_dim: int, capacity: int = 256) -> None:
        # Row t + 1: after step t; in the space's type (uint8 images stay uint8), a dict of arrays for a Dict space.
        self.observations = empty_observations(observation_space, (capacity + 1, n_envs))
        self.actions = np.zeros((capacity, n_envs, action_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity, n_envs), dtype=np.float32)
        self.terminated = np.zeros((capacity, n_envs), dtype=bool)
        self.truncated = np.zeros((capacity, n_envs), dtype=bool)
        self.running = np.zeros((capacity, n_envs), dtype=bool)

    def ensure(self, n_steps: int) -> None:
        """Make room for ``n_steps`` steps."""
        capacity = len(self.rewards)
        if n_steps <= capacity:
            return

        def grow(old: np.ndarray) -> np.ndarray:
            new = np.zeros((len(old) + capacity, *old.shape[1:]), dtype=old.dtype)
            new[: len(old)] = old
            return new

        for name, old in list(vars(self).items()):
            setattr(self, name, map_observations(grow, old))


def _write_rows(row: int) -> Any:
    """:return: A function writing a batch of observations into row ``row`` of a record's array (for map_observations)"""

    def write(target: np.ndarray, value: np.ndarray) -> np.ndarray:
        target[row] = value
        return target

    return write


def rollout_population(
    envs: list[gym.Env],
    actor: StackedActor,
    population: th.Tensor,
    seeds: np.ndarray,
    normalizer: ObservationNormalizer | None = None,
    collect_transitions: bool = True,
    max_episode_steps: int | None = None,
) -> PopulationRollout:
    """
    Play one episode per ``(individual, episode)`` pair, all in lockstep, with deterministic actions.

    Environment ``i * n_episodes + j`` plays episode ``j`` of individual ``i``, reset with ``seeds[i, j]``; an
    environment that finished its episode is not stepped again. The actions of all individuals come from one
    forward pass per step. Transitions come step by step, and within a step environment by environment.

    :param envs: At least ``population_size * n_episodes`` environments with the population's spaces
    :param actor: Stacked forward pass of the population's architecture
    :param population: ``(population_size, n_params)``
    :param seeds: Reset seeds, integer array of shape ``(population_size, n_episodes)``
    :param normalizer: Applied to observations before the forward pass (None: raw observations)
    :param collect_transitions: Whether to return the transitions
    :param max_episode_steps: Truncate every episode after this many steps, as a ``TimeLimit`` would (None: only
        the environment ends episodes); the budget rule of GA and X-DDPG uses it
    :return: Returns, lengths and transitions
    :raises IndividualEvaluationError: when an environment raises, naming the individual and the seed
    """
    start = time.perf_counter()
    population_size, n_episodes = seeds.shape
    n_envs = population_size * n_episodes
    if len(envs) < n_envs:
        raise ValueError(f"rollout_population needs {n_envs} environments, got {len(envs)}")
    check_max_episode_steps(max_episode_steps)
    # Every episode of the rollout starts at step 0, so the lockstep step is each episode's own step count.
    last_step = max_episode_steps - 1 if max_episode_steps is not None else -1
    action_space = envs[0].action_space
    assert isinstance(action_space, spaces.Box)
    # Actions are flat, as the actor outputs them and SB3's buffers store them; the env gets them in its shape.
    low, high = action_space.low.reshape(-1), action_space.high.reshape(-1)

    flat_seeds = seeds.reshape(-1)
    first = []
    for k, seed in enumerate(flat_seeds):
        try:
            first.append(envs[k].reset(seed=int(seed))[0])
        except Exception as error:
            raise IndividualEvaluationError(k // n_episodes, int(seed), error) from error
    record = _StepRecord(n_envs, envs[0].observation_space, low.shape[0])
    map_observations(_write_rows(0), record.observations, stack_observations(first))

    # The forward pass covers only the individuals with an episode still running, so the tail of a generation
    # (a few long episodes) does not pay for the whole population; the stack shrinks when one is done.
    stacked = actor.stack(population)
    alive = np.arange(population_size)
    episodes_left = np.full(population_size, n_episodes)
    running = list(range(n_envs))
    step = 0
    n_cut = 0
    while running:
        record.ensure(step + 1)
        record.running[step, running] = True
        inputs = index_observations(record.observations, step)
        if normalizer is not None:
            inputs = normalizer(inputs)
        inputs = map_observations(lambda array: array.reshape(population_size, n_episodes, *array.shape[1:]), inputs)
        actions = record.actions[step]
        if len(alive) == population_size:
            actions[:] = actor.forward(stacked, inputs).reshape(n_envs, -1)
        else:
            alive_inputs = index_observations(inputs, alive)
            actions.reshape(population_size, n_episodes, -1)[alive] = actor.forward(stacked, alive_inputs)
        # SB3's unscale_action, to the bit (even on [-1, 1], where it rounds, and in the space's float type): the
        # same actions as predict().
        env_actions = (low + 0.5 * (actions + 1.0) * (high - low)).reshape(n_envs, *action_space.shape)
        next_observations = index_observations(record.observations, step + 1)
        rewards = record.rewards[step]
        terminated, truncated = record.terminated[step], record.truncated[step]
        still_running = []
        shrink = False  # whether an individual played its last episode this step
        for k in running:
            try:
                obs, reward, term, trunc, _ = envs[k].step(env_actions[k])
            except Exception as error:
                raise IndividualEvaluationError(k // n_episodes, int(flat_seeds[k]), error) from error
            if isinstance(obs, dict):
                for key, value in obs.items():
                    next_observations[key][k] = value
            else:
                next_observations[k] = obs
            rewards[k] = reward
            if step == last_step and not (term or trunc):
                trunc = True
                n_cut += 1
            if term or trunc:
                terminated[k], truncated[k] = term, trunc
                individual = k // n_episodes
                episodes_left[individual] -= 1
                shrink = shrink or episodes_left[individual] == 0
            else:
                still_running.append(k)
        running = still_running
        step += 1
        if shrink and running:
            keep = np.flatnonzero(episodes_left[alive])
            stacked, alive = actor.select(stacked, keep), alive[keep]

    mask = record.running[:step]
    # Summed in time order in float64 (numpy reduces axis 0 row by row), as an episode loop would.
    returns = record.rewards[:step].astype(np.float64).sum(axis=0)
    lengths = mask.sum(axis=0)
    transitions = None
    if collect_transitions:
        terminated, truncated = record.terminated[:step][mask], record.truncated[:step][mask]
        transitions = Transitions(
            map_observations(lambda array: array[:step][mask], record.observations),
            map_observations(lambda array: array[1 : step + 1][mask], record.observations),
            record.actions[:step][mask],
            record.rewards[:step][mask],
            (terminated | truncated).astype(np.float32),
            (truncated & ~terminated).astype(np.float32),
            np.broadcast_to(np.repeat(np.arange(population_size), n_episodes), mask.shape)[mask],
        )
    return PopulationRollout(
        returns.reshape(population_size, n_episodes),
        lengths.reshape(population_size, n_episodes),
        transitions,
        time.perf_counter() - start,
        n_cut,
    )


def check_max_episode_steps(max_episode_steps: int | None) -> None:
    """:raises ValueError: unless ``max_episode_steps`` is None or >= 1"""
    if max_episode_steps is not None:
        check_int("max_episode_steps (or None)", max_episode_steps, low=1)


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
        max_episode_steps: int | None = None,
    ) -> PopulationRollout:
        """
        :param population: ``(population_size, n_params)``
        :param seeds: Reset seed of each episode, integer array of shape ``(population_size, n_episodes)``
        :param normalizer: Observation normalization to apply before the forward pass
        :param collect_transitions: Whether to return the transitions
        :param max_episode_steps: Truncate every episode after this many steps (None: no limit of our own)
        :return: The evaluation result
        """

    # What submit() started and result() has not returned yet (evaluators without workers: the finished result).
    _pending: Any = None

    def submit(
        self,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None = None,
        collect_transitions: bool = True,
        max_episode_steps: int | None = None,
    ) -> None:
        """
        Start an evaluation and return without waiting for it where the evaluator has workers (an evaluator without
        workers evaluates here, at once); :meth:`result` returns it. One evaluation at a time.

        :param population: ``(population_size, n_params)``, copied before this returns
        :param seeds: Reset seed of each episode, integer array of shape ``(population_size, n_episodes)``
        :param normalizer: Observation normalization to apply before the forward pass
        :param collect_transitions: Whether to return the transitions
        :param max_episode_steps: Truncate every episode after this many steps (None: no limit of our own)
        """
        if self._pending is not None:
            raise RuntimeError("An evaluation is already running: call result() before submitting another one")
        self._pending = self.evaluate(population, seeds, normalizer, collect_transitions, max_episode_steps)

    def ready(self) -> bool:
        """:return: Whether :meth:`result` would return without waiting."""
        return True

    def result(self) -> PopulationRollout:
        """:return: The evaluation :meth:`submit` started (waits for it)."""
        if self._pending is None:
            raise RuntimeError("No evaluation was submitted")
        rollout, self._pending = self._pending, None
        return rollout

    def close(self) -> None:
        """Release the evaluator's environments and workers."""


def wave_width(population_size: int, n_episodes: int, max_envs: int) -> int:
    """
    :param population_size: Number of individuals
    :param n_episodes: Episodes per individual
    :param max_envs: The evaluator's ``max_envs``
    :return: How many episodes of every individual :class:`InProcessEvaluator` plays in one wave (the episodes
        of wave ``w`` are ``w * width ... (w + 1) * width - 1``)
    """
    return max(1, min(n_episodes, max_envs // population_size))


def transition_layout(lengths: np.ndarray, max_envs: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Which episode and step each row of :meth:`InProcessEvaluator.evaluate`'s transitions comes from, computed
    from the episode lengths alone (rows are wave by wave, then step by step, then environment by environment).

    :param lengths: Episode lengths of the evaluation, ``(population_size, n_episodes)``
    :param max_envs: The evaluator's ``max_envs``
    :return: Episode index and step index (0 for an episode's first transition) of every row
    """
    population_size, n_episodes = lengths.shape
    width = wave_width(population_size, n_episodes, max_envs)
    episodes, steps = [], []
    for first in range(0, n_episodes, width):
        wave = lengths[:, first : first + width]
        flat = wave.reshape(-1)
        env_of_row = np.repeat(np.arange(len(flat)), flat)
        step_of_row = np.arange(len(env_of_row)) - np.repeat(np.cumsum(flat) - flat, flat)
        order = np.lexsort((env_of_row, step_of_row))  # the rollout emits, at each step, the running envs in order
        episodes.append(first + env_of_row[order] % wave.shape[1])
        steps.append(step_of_row[order])
    return np.concatenate(episodes), np.concatenate(steps)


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
        max_episode_steps: int | None = None,
    ) -> PopulationRollout:
        start = time.perf_counter()
        population_size, n_episodes = seeds.shape
        per_wave = wave_width(population_size, n_episodes, self.max_envs)
        self._ensure_envs(population_size * per_wave)
        waves = [
            rollout_population(
                self.envs,
                self.actor,
                population,
                seeds[:, j : j + per_wave],
                normalizer,
                collect_transitions,
                max_episode_steps,
            )
            for j in range(0, n_episodes, per_wave)
        ]
        transitions = Transitions.concatenate([w.transitions for w in waves]) if collect_transitions else None  # type: ignore[misc]
        return PopulationRollout(
            np.concatenate([w.returns for w in waves], axis=1),
            np.concatenate([w.lengths for w in waves], axis=1),
            transitions,
            time.perf_counter() - start,
            sum(w.n_cut for w in waves),
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()
        self.envs = []


# Where a population can be evaluated: "in_process" (batched rollouts in the learner's process), "processes"
# (local worker processes), "ray" (Ray actors on the cluster ray.init reaches); "auto" picks one, see
# resolve_evaluator.
EVALUATOR_KINDS = ("auto", "in_process", "processes", "ray")

# "auto" uses worker processes from this many usable cores on. Measured (docs/performance.md): with 2 cores, two
# workers barely beat the in-process evaluator once the learner, the explorers and the pipe traffic are counted,
# and a worker pool costs a process start and a second copy of every environment.
AUTO_PROCESSES_MIN_CORES = 4


def check_evaluator_args(evaluator: str, n_eval_workers: int | None, eval_timeout: float | None = None) -> None:
    """
    Validate the evaluator settings of an algorithm.

    :param evaluator: One of :data:`EVALUATOR_KINDS`
    :param n_eval_workers: Number of workers, or None
    :param eval_timeout: Seconds a worker evaluation may take, or None
    :raises ValueError: naming the offending parameter and the allowed values
    :raises ImportError: for ``evaluator="ray"`` when Ray is not installed
    """
    if evaluator not in EVALUATOR_KINDS:
        raise ValueError(f"evaluator must be one of {EVALUATOR_KINDS}, got {evaluator!r}")
    if n_eval_workers is not None:
        check_int("n_eval_workers (or None: one per CPU core)", n_eval_workers, low=1)
    if eval_timeout is not None:
        check_float("eval_timeout (or None: no limit)", eval_timeout, low=0.0)
    if evaluator == "ray":
        from sb3_xddpg.common.parallel import ray_is_installed

        if not ray_is_installed():
            raise ImportError("evaluator='ray' needs Ray: pip install sb3-xddpg[ray]")


def resolve_evaluator(evaluator: str, n_eval_workers: int | None) -> str:
    """
    What ``"auto"`` means here: ``"processes"`` when ``n_eval_workers`` asks for more than one worker, or when it
    is None and this process may use at least :data:`AUTO_PROCESSES_MIN_CORES` cores; ``"in_process"``
    otherwise. Never ``"ray"``: a cluster is something the user chooses. Other kinds are returned unchanged.

    :param evaluator: One of :data:`EVALUATOR_KINDS`
    :param n_eval_workers: Number of workers, or None
    :return: The concrete kind
    """
    if evaluator != "auto":
        return evaluator
    from sb3_xddpg.common.parallel import usable_cores

    if n_eval_workers is not None:
        return "processes" if n_eval_workers > 1 else "in_process"
    return "processes" if usable_cores() >= AUTO_PROCESSES_MIN_CORES else "in_process"


def make_evaluator(
    evaluator: str,
    env_fn: EnvFactory,
    actor: Actor,
    n_eval_workers: int | None = None,
    eval_timeout: float | None = None,
) -> PopulationEvaluator:
    """
    Build the population evaluator an algorithm asked for.

    :param evaluator: One of :data:`EVALUATOR_KINDS` (``"auto"``: see :func:`resolve_evaluator`)
    :param env_fn: Returns a new environment (picklable by cloudpickle for ``"processes"`` and ``"ray"``)
    :param actor: Actor with the population's architecture
    :param n_eval_workers: Number of worker processes / Ray actors (None: one per usable core / cluster CPU)
    :param eval_timeout: Seconds a worker evaluation may take (None: no limit; the in-process evaluator has none)
    :return: The evaluator
    """
    check_evaluator_args(evaluator, n_eval_workers, eval_timeout)
    kind = resolve_evaluator(evaluator, n_eval_workers)
    if kind == "in_process":
        return InProcessEvaluator(env_fn, actor)
    from sb3_xddpg.common.parallel import ProcessEvaluator, RayEvaluator

    if kind == "processes":
        return ProcessEvaluator(env_fn, actor, n_eval_workers, timeout=eval_timeout)
    return RayEvaluator(env_fn, actor, n_eval_workers, timeout=eval_timeout)
