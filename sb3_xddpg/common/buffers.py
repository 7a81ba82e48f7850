"""Replay buffer made of several memories: explorers', episodic (AE-DDPG) and genetic (X-DDPG)."""

from collections import deque
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecNormalize

from sb3_xddpg.common.checks import check_float, check_int
from sb3_xddpg.common.evaluation import Transitions
from sb3_xddpg.common.loading import upgrade_buffer_state
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.observations import stack_observations
from sb3_xddpg.common.replay import (
    composition,
    concatenate_samples,
    extend_buffer,
    finite_rows,
    name_fields,
    row,
    sample_arrays,
    which_non_finite,
)

MEMORY_NAMES = ("explorer", "episodic", "genetic")


class SplitReplayBuffer(ReplayBuffer):
    """
    A replay buffer of up to three memories, each batch drawn from them in fixed proportions: the **explorer**
    memory (its own storage, filled by ``add``), the **episodic** one (AE-DDPG: whole explorer episodes whose return
    reaches the ``episodic_return_quantile`` of the last ``episodic_window``; the first is kept) and the **genetic**
    one (X-DDPG: the GA's evaluation transitions, :meth:`add_genetic`). A batch takes ``genetic_fraction`` and
    ``episodic_fraction`` of its rows from those two (largest-remainder rounding; an empty memory's share goes to the
    others) and the rest from the explorers'. Usable as any SB3 off-policy algorithm's ``replay_buffer_class``.

    :param buffer_size: Capacity of the explorer memory (transitions)
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of explorers (parallel environments)
    :param optimize_memory_usage: Not supported (must be False)
    :param handle_timeout_termination: Treat time-limit truncation as non-terminal (SB3's default)
    :param genetic_buffer_size: Capacity of the genetic memory; None means ``buffer_size``; 0 disables it
    :param genetic_fraction: Fraction of each batch drawn from the genetic memory, in [0, 1]
    :param episodic_buffer_size: Capacity of the episodic memory; 0 disables it
    :param episodic_fraction: Fraction of each batch drawn from the episodic memory (AE-DDPG's rho), in [0, 1]
    :param episodic_return_quantile: Quantile of recent episode returns an episode must reach to be kept, in [0, 1]
    :param episodic_window: Number of recent explorer episodes the quantile is computed over (>= 1)
    """

    #: The buffer class of the episodic and genetic memories (each stores one env's rows).
    memory_class: type[ReplayBuffer] = ReplayBuffer

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        genetic_buffer_size: int | None = None,
        genetic_fraction: float = 0.5,
        episodic_buffer_size: int = 0,
        episodic_fraction: float = 0.0,
        episodic_return_quantile: float = 0.8,
        episodic_window: int = 100,
    ) -> None:
        # The one place the memory settings are checked (AE-DDPG and X-DDPG build their buffer at construction).
        check_int("buffer_size", buffer_size, low=1)
        if genetic_buffer_size is None:
            genetic_buffer_size = buffer_size
        check_memory_settings(genetic_buffer_size, genetic_fraction, episodic_buffer_size, episodic_fraction)
        check_float("episodic_return_quantile", episodic_return_quantile, 0.0, 1.0)
        check_int("episodic_window", episodic_window, low=1)
        if optimize_memory_usage:
            raise ValueError("SplitReplayBuffer does not support optimize_memory_usage=True")
        if isinstance(observation_space, spaces.Dict) != issubclass(self.memory_class, DictReplayBuffer):
            raise ValueError(
                f"{type(self).__name__} does not store {type(observation_space).__name__} observations: use "
                f"{'DictSplitReplayBuffer' if isinstance(observation_space, spaces.Dict) else 'SplitReplayBuffer'}"
            )
        self.genetic: ReplayBuffer | None = None
        self.episodic: ReplayBuffer | None = None
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )

        def memory(size: int) -> ReplayBuffer | None:
            if size == 0:
                return None
            return self.memory_class(
                size,
                observation_space,
                action_space,
                device=self.device,
                handle_timeout_termination=handle_timeout_termination,
            )

        self.genetic = memory(genetic_buffer_size)
        self.episodic = memory(episodic_buffer_size)
        self.genetic_fraction = genetic_fraction
        self.episodic_fraction = episodic_fraction
        self.episodic_return_quantile = episodic_return_quantile
        self.recent_episode_returns: deque[float] = deque(maxlen=episodic_window)
        # The newest transitions of each explorer's current episode (at most what the episodic memory holds: only those
        # of a kept episode enter it) and its return so far, until it ends and is kept or dropped, and the explorers
        # whose current episode had a non-finite transition.
        self._open_episodes: list[deque[tuple]] = []
        self._open_returns: list[float] = []
        self._spoiled_episodes: set[int] = set()
        self.drop_open_episodes()
        #: Non-finite transitions kept out of each memory (the episodic one takes only what the explorers' add sees).
        self.n_non_finite = {"explorer": 0, "genetic": 0}
        #: Which fields of those transitions held the non-finite values (names of
        #: :data:`~sb3_xddpg.common.replay.CHECKED_FIELDS`).
        self.non_finite_fields: set[str] = set()
        self._warned_non_finite = False

    def __setstate__(self, state: dict[str, Any]) -> None:
        upgrade_buffer_state(state)
        self.__dict__.update(state)

    @property
    def device(self) -> th.device:
        return self._device

    @device.setter
    def device(self, device: th.device | str) -> None:
        # load_replay_buffer() moves the buffer by assigning .device: the inner memories must follow.
        self._device = get_device(device)
        for inner in (getattr(self, "genetic", None), getattr(self, "episodic", None)):
            if inner is not None:
                inner.device = self._device

    def add(
        self,
        obs: Any,
        next_obs: Any,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Add one step of every explorer to the explorer memory and to their open episodes. A step with a NaN or
        infinite transition is kept out for all explorers (one row holds them), and that explorer's episode out of the
        episodic memory; counted in :attr:`n_non_finite`, the first warned about.

        :param obs: Observations of every explorer, before the step
        :param next_obs: Observations after the step
        :param action: Actions taken, in the policy's scale
        :param reward: Rewards received
        :param done: Whether each explorer's episode ended
        :param infos: Info dicts of the step (``TimeLimit.truncated`` marks a timeout)
        """
        finite = finite_rows(self.n_envs, obs, next_obs, action, reward)
        if finite.all():
            super().add(obs, next_obs, action, reward, done, infos)
        else:
            fields = which_non_finite(
                self.n_envs, observations=obs, next_observations=next_obs, actions=action, rewards=reward
            )
            self._count_non_finite("explorer", int((~finite).sum()), fields)
        if self.episodic is None:
            return
        action = action.reshape((self.n_envs, self.action_dim))
        for i in range(self.n_envs):
            if finite[i]:
                timeout = float(infos[i].get("TimeLimit.truncated", False))
                step = (
                    row(obs, i),
                    row(next_obs, i),
                    np.array(action[i]),
                    float(reward[i]),
                    float(done[i]),
                    timeout,
                )
                self._open_episodes[i].append(step)
                self._open_returns[i] += step[3]
            else:
                self._spoiled_episodes.add(i)
            if done[i]:
                self._close_episode(i)

    def _count_non_finite(self, memory: str, n: int, fields: list[str]) -> None:
        """Count ``n`` transitions kept out of ``memory`` for non-finite ``fields``, warning the first time."""
        self.non_finite_fields.update(fields)
        if not self._warned_non_finite:
            self._warned_non_finite = True
            from_an_actor = "actions" in fields and "observations" not in fields
            if from_an_actor and memory == "explorer":
                source = (
                    "The actions were non-finite where the observations were not, so the learner's actor gave them: "
                    "its training diverged (lower learning_rate, or scale the rewards)."
                )
            elif from_an_actor:
                source = (
                    "The actions were non-finite where the observations were not, so an individual's actor gave them: "
                    "parameters too large for float32 act NaN (a guided offspring: lower guided_learning_rate)."
                )
            else:
                source = "Wrap the env in stable_baselines3.common.vec_env.VecCheckNan to find where they come from."
            warn(
                f"SplitReplayBuffer: {n} transition(s) with NaN or infinite {name_fields(fields)} were kept "
                f"out of the {memory} memory; every such transition is dropped and counted (memory/non_finite_dropped). "
                + source,
                RuntimeWarning,
            )
        self.n_non_finite[memory] += n

    def drop_open_episodes(self) -> None:
        """Forget the explorers' unfinished episodes (their envs were reset): none of them enters the episodic memory."""
        capacity = self.episodic.buffer_size if self.episodic is not None else 0
        self._open_episodes = [deque(maxlen=capacity) for _ in range(self.n_envs)]
        self._open_returns = [0.0] * self.n_envs
        self._spoiled_episodes = set()

    def _close_episode(self, env_index: int) -> None:
        assert self.episodic is not None
        steps = list(self._open_episodes[env_index])
        self._open_episodes[env_index].clear()
        episode_return = self._open_returns[env_index]
        self._open_returns[env_index] = 0.0
        if env_index in self._spoiled_episodes or not np.isfinite(episode_return):
            # An episode with a non-finite transition is incomplete and its return says nothing: it neither enters the
            # memory nor the returns the quantile is taken over (one NaN there would make every later test fail).
            self._spoiled_episodes.discard(env_index)
            return
        history = self.recent_episode_returns
        keep = len(history) == 0 or episode_return >= np.quantile(np.asarray(history), self.episodic_return_quantile)
        history.append(episode_return)
        if keep:
            obs, next_obs, actions, rewards, dones, timeouts = zip(*steps, strict=True)
            extend_buffer(
                self.episodic,
                Transitions(
                    stack_observations(list(obs)),
                    stack_observations(list(next_obs)),
                    np.asarray(actions, dtype=np.float32),
                    np.asarray(rewards, dtype=np.float32),
                    np.asarray(dones, dtype=np.float32),
                    np.asarray(timeouts, dtype=np.float32),
                    np.zeros(len(steps), dtype=np.int64),
                ),
            )

    def add_genetic(self, transitions: Transitions) -> None:
        """
        Add evaluation transitions of the GA to the genetic memory.

        :param transitions: Rows to add (unnormalized observations, actions in [-1, 1]; non-finite ones are dropped)
        """
        if self.genetic is None:
            raise ValueError("This SplitReplayBuffer has no genetic memory (genetic_buffer_size=0)")
        n = len(transitions)
        finite = finite_rows(
            n, transitions.observations, transitions.next_observations, transitions.actions, transitions.rewards
        )
        if not finite.all():
            fields = which_non_finite(
                n,
                observations=transitions.observations,
                next_observations=transitions.next_observations,
                actions=transitions.actions,
                rewards=transitions.rewards,
            )
            self._count_non_finite("genetic", int(n - finite.sum()), fields)
            transitions = transitions.take(np.flatnonzero(finite))
        extend_buffer(self.genetic, transitions)

    def memory_settings(self) -> dict[str, Any]:
        """:return: Which memories exist and how batches are drawn from them (see :func:`memory_settings`)"""
        return memory_settings(
            self.genetic.buffer_size if self.genetic is not None else 0,
            self.genetic_fraction,
            self.episodic.buffer_size if self.episodic is not None else 0,
            self.episodic_fraction,
            self.episodic_return_quantile,
        )

    def memory_sizes(self) -> dict[str, int]:
        """:return: Number of transitions in each memory."""
        return {
            "explorer": self.size() * self.n_envs,
            "episodic": self.episodic.size() if self.episodic is not None else 0,
            "genetic": self.genetic.size() if self.genetic is not None else 0,
        }

    def batch_composition(self, batch_size: int) -> dict[str, int]:
        """
        :param batch_size: Size of the batch
        :return: How many rows of a batch come from each memory
        """
        sizes = self.memory_sizes()
        filled = tuple(sizes[name] > 0 for name in MEMORY_NAMES)
        if not any(filled):
            raise ValueError(self._empty_message())
        counts = composition(batch_size, self.genetic_fraction, self.episodic_fraction, filled)
        return dict(zip(MEMORY_NAMES, counts, strict=True))

    def _empty_message(self) -> str:
        """:return: Why every memory is empty, and what to do, for the error of sampling from them"""
        dropped = sum(self.n_non_finite.values())
        if dropped == 0:
            return "Cannot sample from an empty SplitReplayBuffer: no memory holds a transition yet"
        sources = {"explorer": "from the explorers", "genetic": "from the population's rollouts"}
        counts = ", ".join(f"{n} {sources[memory]}" for memory, n in self.n_non_finite.items() if n > 0)
        return (
            "Cannot sample from an empty SplitReplayBuffer: every memory is empty because what was added was dropped as "
            f"non-finite: {dropped} transition(s) held NaN or infinite {name_fields(self.non_finite_fields)} ({counts}; "
            "counted in n_non_finite, logged as memory/non_finite_dropped). The env must give finite values: wrap it in "
            "stable_baselines3.common.vec_env.VecCheckNan(env, raise_exception=True) to find the first step that gives one, "
            "and fix the env (or its reward wrapper) there."
        )

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Any:
        """
        Sample a batch made of the memories in the configured proportions (see the class docstring).

        :param batch_size: Number of transitions
        :param env: VecNormalize to normalize observations and rewards with, as in :class:`ReplayBuffer`
        :return: The batch, explorer rows first, then episodic, then genetic
        """
        counts = self.batch_composition(batch_size)
        memories: dict[str, ReplayBuffer | None] = {"explorer": self, "episodic": self.episodic, "genetic": self.genetic}
        drawn = [(memory, count) for name, count in counts.items() if count > 0 and (memory := memories[name]) is not None]
        if len(drawn) > 1 and all(self._draws_as_sb3(memory) for memory, _ in drawn):
            # The memories' rows as SB3 would draw them, joined before they become tensors (one per field).
            fields = zip(*(sample_arrays(memory, count, env) for memory, count in drawn), strict=True)
            return ReplayBufferSamples(*(self.to_torch(np.concatenate(arrays)) for arrays in fields))
        parts = []
        for memory, count in drawn:
            parts.append(super().sample(count, env=env) if memory is self else memory.sample(count, env=env))
        return parts[0] if len(parts) == 1 else concatenate_samples(parts)

    def _draws_as_sb3(self, memory: ReplayBuffer) -> bool:
        """
        :param memory: This buffer (its explorer memory) or one of its inner memories
        :return: Whether its ``sample`` is SB3's ``ReplayBuffer.sample``, which :func:`sample_arrays` draws as it does
        """
        kind = type(memory)
        sample_kept = memory is self or kind.sample is ReplayBuffer.sample  # this buffer's explorer rows: super().sample
        return sample_kept and kind._get_samples is ReplayBuffer._get_samples and kind.to_torch is ReplayBuffer.to_torch


class DictSplitReplayBuffer(SplitReplayBuffer, DictReplayBuffer):
    """:class:`SplitReplayBuffer` for Dict observation spaces (``MultiInputPolicy``), with its parameters."""

    memory_class = DictReplayBuffer


def memory_settings(
    genetic_buffer_size: int | None,
    genetic_fraction: float,
    episodic_buffer_size: int,
    episodic_fraction: float,
    episodic_return_quantile: float,
) -> dict[str, Any]:
    """
    :return: What a model's memory arguments make of a :class:`SplitReplayBuffer`: which memories exist, and how
        batches are drawn from them (capacities aside)
    """
    return dict(
        genetic_memory=genetic_buffer_size is None or genetic_buffer_size > 0,  # None: the explorer memory's size
        episodic_memory=episodic_buffer_size > 0,
        genetic_fraction=genetic_fraction,
        episodic_fraction=episodic_fraction,
        episodic_return_quantile=episodic_return_quantile,
    )


def check_memory_settings(
    genetic_buffer_size: int, genetic_fraction: float, episodic_buffer_size: int, episodic_fraction: float
) -> None:
    """
    Validate the memory sizes and batch fractions of a :class:`SplitReplayBuffer`.

    :raises ValueError: naming the offending parameter and the allowed range
    """
    for name, value in (("genetic_fraction", genetic_fraction), ("episodic_fraction", episodic_fraction)):
        check_float(name, value, 0.0, 1.0)
    if genetic_fraction + episodic_fraction > 1.0:
        raise ValueError(
            f"genetic_fraction + episodic_fraction must be <= 1 (the rest of each batch comes from the explorers), "
            f"got {genetic_fraction} + {episodic_fraction}"
        )
    for name, value in (("genetic_buffer_size", genetic_buffer_size), ("episodic_buffer_size", episodic_buffer_size)):
        check_int(name, value, low=0)
    if genetic_buffer_size == 0 and genetic_fraction > 0:
        raise ValueError("genetic_fraction must be 0 when genetic_buffer_size is 0 (there is no genetic memory)")
    if episodic_buffer_size == 0 and episodic_fraction > 0:
        raise ValueError("episodic_fraction must be 0 when episodic_buffer_size is 0 (there is no episodic memory)")
