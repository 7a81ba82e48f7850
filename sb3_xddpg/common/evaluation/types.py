"""What a population evaluation takes and gives, and :class:`PopulationEvaluator`, the interface of every evaluator."""

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from sb3_xddpg.common.observations import Observations, concatenate_observations, index_observations


@dataclass
class ObservationNormalizer:
    """
    A frozen, picklable copy of a ``VecNormalize``'s observation statistics, to normalize as the learner does.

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
        :return: A snapshot of its observation statistics; None when it does not normalize observations
        """
        if venv is None or not venv.norm_obs:
            return None
        if isinstance(venv.obs_rms, dict):
            mean = {key: rms.mean.copy() for key, rms in venv.obs_rms.items()}
            var = {key: rms.var.copy() for key, rms in venv.obs_rms.items()}
            return cls(mean, var, float(venv.clip_obs), float(venv.epsilon))
        return cls(venv.obs_rms.mean.copy(), venv.obs_rms.var.copy(), float(venv.clip_obs), float(venv.epsilon))

    @classmethod
    def from_model(cls, model: BaseAlgorithm) -> "ObservationNormalizer | None":
        """
        :param model: An SB3 algorithm
        :return: A snapshot of its VecNormalize's observation statistics (see :meth:`from_vec_normalize`)
        """
        return cls.from_vec_normalize(model.get_vec_normalize_env())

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
    Transitions of many episodes, one row per step: unnormalized observations, actions in [-1, 1] as SB3 stores them,
    ``timeouts`` (truncation alone) and the ``individuals`` that played them.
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
    :param returns: Undiscounted episode returns, shape ``(population_size, n_episodes)``
    :param lengths: Episode lengths, same shape
    :param transitions: Every transition, or None if they were not collected
    :param seconds: Wall-clock time the evaluation took
    :param n_cut: Episodes the evaluation's ``max_episode_steps`` truncated (the environment had not ended them)
    :param horizon_cut: With a ``horizon``: which episodes it cut (the environment had not ended them), same shape
    :param final_observations: With a ``horizon``: the unnormalized observation each episode ended on, ``returns``-shaped
    :param bootstrap: The discounted values added to the returns of the episodes the horizon cut (0 elsewhere), or None
    """

    returns: np.ndarray
    lengths: np.ndarray
    transitions: Transitions | None
    seconds: float = 0.0
    n_cut: int = 0
    horizon_cut: np.ndarray | None = None
    final_observations: Observations | None = None
    bootstrap: np.ndarray | None = None

    @property
    def values(self) -> np.ndarray:
        """The value of each episode: its return, plus its ``bootstrap`` if any."""
        return self.returns if self.bootstrap is None else self.returns + self.bootstrap

    @property
    def fitness(self) -> np.ndarray:
        """Scalar fitness: the mean value of each individual's episodes (NaN if any of them is NaN)."""
        return self.values.mean(axis=1)

    @property
    def n_horizon_cut(self) -> int:
        """Episodes the evaluation's ``horizon`` cut."""
        return 0 if self.horizon_cut is None else int(self.horizon_cut.sum())

    @property
    def n_steps(self) -> int:
        """Environment steps the evaluation took."""
        return int(self.lengths.sum())


@dataclass(frozen=True)
class EvaluationRequest:
    """
    What :meth:`PopulationEvaluator.submit` was asked to evaluate, as the evaluators receive it.

    :param population: ``(population_size, n_params)``
    :param seeds: Reset seed of each episode, integer array of shape ``(population_size, n_episodes)``
    :param normalizer: Observation normalization to apply before the forward pass (None: none)
    :param collect_transitions: Whether to return the transitions
    :param max_episode_steps: Truncate every episode after this many steps (None: no limit of our own)
    :param horizon: Cut every episode after this many steps, to be valued by a critic (None: none)
    """

    population: th.Tensor
    seeds: np.ndarray
    normalizer: ObservationNormalizer | None = None
    collect_transitions: bool = True
    max_episode_steps: int | None = None
    horizon: int | None = None


class PendingEvaluation:
    """
    An evaluation :meth:`PopulationEvaluator.submit` started: :meth:`ready` never waits, :meth:`result` waits, once.

    :param evaluator: The evaluator that runs it
    :param rollout: The result, when the evaluation is already done (evaluators without workers)
    :param context: What the evaluator needs to collect the result later (worker evaluators)
    """

    def __init__(
        self, evaluator: "PopulationEvaluator", rollout: PopulationRollout | None = None, context: Any = None
    ) -> None:
        self.evaluator = evaluator
        self.context = context
        self._rollout = rollout
        self._taken = False
        self.dropped = False

    def ready(self) -> bool:
        """:return: Whether :meth:`result` would return without waiting."""
        return self._rollout is not None or self.dropped or self._taken or self.evaluator.pending_ready(self)

    def result(self) -> PopulationRollout:
        """
        :return: The evaluation (waits for it)
        :raises RuntimeError: if it was taken already, or dropped when its evaluator was closed
        """
        if self.dropped:
            raise RuntimeError("This evaluation was dropped: its evaluator was closed before it finished")
        if self._taken:
            raise RuntimeError("This evaluation's result was already taken")
        self._taken = True
        try:
            if self._rollout is None:
                self._rollout = self.evaluator.pending_result(self)
            return self._rollout
        finally:
            self.evaluator.release(self)


class PopulationEvaluator(ABC):
    """Evaluates a population: the returns and transitions of ``n_episodes`` episodes per individual."""

    _running: PendingEvaluation | None = None

    def submit(
        self,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None = None,
        collect_transitions: bool = True,
        max_episode_steps: int | None = None,
        horizon: int | None = None,
    ) -> PendingEvaluation:
        """
        Start an evaluation, returning at once where the evaluator has workers; one evaluation at a time.

        :param population: ``(population_size, n_params)``, copied before this returns
        :param seeds: Reset seed of each episode, integer array of shape ``(population_size, n_episodes)``
        :param normalizer: Observation normalization to apply before the forward pass
        :param collect_transitions: Whether to return the transitions
        :param max_episode_steps: Truncate every episode after this many steps (None: no limit of our own)
        :param horizon: Cut every episode after this many steps, as truncated, and say which it cut (None: none)
        :return: The handle of the evaluation
        :raises RuntimeError: if the result of the previous evaluation was not taken yet
        """
        if self._running is not None:
            raise RuntimeError("An evaluation is already running: take its result() before submitting another one")
        request = EvaluationRequest(population, seeds, normalizer, collect_transitions, max_episode_steps, horizon)
        self._running = self._submit(request)
        return self._running

    def evaluate(
        self,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None = None,
        collect_transitions: bool = True,
        max_episode_steps: int | None = None,
        horizon: int | None = None,
    ) -> PopulationRollout:
        """:meth:`submit`, then wait for the result; the parameters are :meth:`submit`'s."""
        return self.submit(population, seeds, normalizer, collect_transitions, max_episode_steps, horizon).result()

    @abstractmethod
    def _submit(self, request: EvaluationRequest) -> PendingEvaluation:
        """Start the evaluation of ``request`` and return its handle."""

    def pending_ready(self, pending: PendingEvaluation) -> bool:
        """
        :param pending: A handle this evaluator returned
        :return: Whether its evaluation has finished (evaluators with workers)
        """
        return True

    def pending_result(self, pending: PendingEvaluation) -> PopulationRollout:
        """
        :param pending: A handle this evaluator returned
        :return: Its result (waits for it; evaluators with workers)
        """
        raise RuntimeError(f"{type(self).__name__} returns its evaluations at submission")

    def release(self, pending: PendingEvaluation) -> None:
        """:param pending: A handle whose result was taken: the evaluator may take the next evaluation"""
        if self._running is pending:
            self._running = None

    def _drop_running(self) -> None:
        """Forget the running evaluation (its workers are gone): its handle raises instead of waiting."""
        if self._running is not None:
            self._running.dropped = True
            self._running = None

    def close(self) -> None:
        """Release the evaluator's environments and workers."""
