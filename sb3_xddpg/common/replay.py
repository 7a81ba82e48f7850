"""Operations on SB3 replay buffers, transitions and batches: bulk writes, finiteness checks, rows and joined samples."""

from functools import lru_cache
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_xddpg.common.evaluation import Transitions
from sb3_xddpg.common.observations import map_observations, observation_arrays


def extend_buffer(buffer: ReplayBuffer, transitions: Transitions) -> None:
    """
    Write many transitions into a single-env :class:`ReplayBuffer` at once (circular, oldest overwritten).

    :param buffer: A replay buffer with ``n_envs == 1``
    :param transitions: Rows to append (observations in any shape holding the buffer's; past capacity, the newest)
    """
    assert buffer.n_envs == 1, "extend_buffer writes into single-env buffers"
    n = len(transitions)
    start = max(0, n - buffer.buffer_size)
    n -= start
    if n == 0:
        return
    rows = (buffer.pos + np.arange(n)) % buffer.buffer_size

    def write(target: np.ndarray, values: np.ndarray) -> np.ndarray:
        # In the buffer's shape (SB3's get_obs_shape): Discrete observations come as (n,), are stored as (n, 1).
        target[rows, 0] = np.asarray(values[start:]).reshape(n, *target.shape[2:])
        return target

    map_observations(write, buffer.observations, transitions.observations)
    map_observations(write, buffer.next_observations, transitions.next_observations)
    buffer.actions[rows, 0] = transitions.actions[start:].reshape(n, buffer.action_dim)
    buffer.rewards[rows, 0] = transitions.rewards[start:]
    buffer.dones[rows, 0] = transitions.dones[start:]
    if buffer.handle_timeout_termination:
        buffer.timeouts[rows, 0] = transitions.timeouts[start:]
    end = buffer.pos + n
    buffer.full = buffer.full or end >= buffer.buffer_size
    buffer.pos = end % buffer.buffer_size


def finite_rows(n: int, *arrays: Any) -> np.ndarray:
    """
    :param n: Number of rows
    :param arrays: Arrays whose first axis has ``n`` rows, or dicts of them (observations of a Dict space)
    :return: For each row, whether all its values are finite
    """
    finite = np.ones(n, dtype=bool)
    for array in arrays:
        for part in observation_arrays(array):
            values = np.asarray(part)
            if values.dtype.kind in "biu":
                continue  # booleans and integers are finite
            if values.dtype.kind != "f":
                values = values.astype(np.float64)
            checked = np.isfinite(values)
            if not checked.all():  # the usual case, all finite, takes one reduction
                finite &= checked.reshape(n, -1).all(axis=1)
    return finite


#: The fields of a transition that :meth:`SplitReplayBuffer.add` and :meth:`~SplitReplayBuffer.add_genetic` check, in
#: the order the messages name them.
CHECKED_FIELDS = ("observations", "next_observations", "actions", "rewards")


def which_non_finite(n: int, **fields: Any) -> list[str]:
    """
    :param n: Number of rows
    :param fields: Arrays (or dicts of them) whose first axis has ``n`` rows, by name
    :return: The names of those that hold a NaN or infinite value, in the order given
    """
    return [name for name, array in fields.items() if not finite_rows(n, array).all()]


def name_fields(fields: Any) -> str:
    """:return: ``fields`` (a collection of :data:`CHECKED_FIELDS`) as words, in that order ("rewards", "...")"""
    names = [name.replace("_", " ") for name in CHECKED_FIELDS if name in fields]
    if not names:
        return "values"
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def row(observations: Any, i: int) -> Any:
    """:return: A copy of row ``i`` of a batch of observations (a dict of them for Dict spaces)"""
    return map_observations(lambda array: np.array(array[i]), observations)


def concatenate_samples(parts: list[Any]) -> Any:
    """:return: Batches of one kind (ReplayBufferSamples or DictReplayBufferSamples) joined, in order"""

    def join(values: tuple) -> Any:
        if values[0] is None:
            return None
        if isinstance(values[0], dict):
            return {key: th.cat([value[key] for value in values]) for key in values[0]}
        return th.cat(values)

    return type(parts[0])(*(join(values) for values in zip(*parts, strict=True)))


def sample_arrays(buffer: ReplayBuffer, batch_size: int, env: VecNormalize | None = None) -> tuple[Any, ...]:
    """
    SB3's ``ReplayBuffer.sample`` (without ``optimize_memory_usage``) up to the tensors: the same random draws, the same
    rows, as arrays, so that the memories' rows can be joined before they become tensors.

    :param buffer: A replay buffer whose ``sample`` is SB3's
    :param batch_size: Number of rows
    :param env: VecNormalize to normalize observations and rewards with, as in SB3
    :return: Observations, actions, next observations, dones (timeouts excepted) and rewards, as SB3's
        ``ReplayBufferSamples`` holds them
    """
    upper_bound = buffer.buffer_size if buffer.full else buffer.pos
    batch_inds = np.random.randint(0, upper_bound, size=batch_size)
    env_indices = np.random.randint(0, high=buffer.n_envs, size=(len(batch_inds),))
    next_obs = buffer._normalize_obs(buffer.next_observations[batch_inds, env_indices, :], env)
    return (
        buffer._normalize_obs(buffer.observations[batch_inds, env_indices, :], env),
        buffer.actions[batch_inds, env_indices, :],
        next_obs,
        (buffer.dones[batch_inds, env_indices] * (1 - buffer.timeouts[batch_inds, env_indices])).reshape(-1, 1),
        buffer._normalize_reward(buffer.rewards[batch_inds, env_indices].reshape(-1, 1), env),
    )


@lru_cache(maxsize=256)
def composition(
    batch_size: int, genetic_fraction: float, episodic_fraction: float, filled: tuple[bool, ...]
) -> tuple[int, ...]:
    """
    :param batch_size: Size of the batch
    :param genetic_fraction: The genetic memory's share
    :param episodic_fraction: The episodic memory's share
    :param filled: Whether the explorer, episodic and genetic memories hold a transition (one at least)
    :return: How many rows of a batch come from each of them (see :meth:`SplitReplayBuffer.batch_composition`)
    """
    weights = np.array([1.0 - genetic_fraction - episodic_fraction, episodic_fraction, genetic_fraction])
    weights = np.maximum(weights, 0.0) * np.array(filled)
    if weights.sum() == 0:
        # Every memory with a share is empty: draw from whichever holds data.
        weights = np.array(filled, dtype=float)
    return tuple(largest_remainder(batch_size, weights).tolist())


def largest_remainder(total: int, weights: np.ndarray) -> np.ndarray:
    """Integer counts summing to ``total``, proportional to ``weights`` (which sum to a positive number)."""
    exact = total * weights / weights.sum()
    counts = np.floor(exact).astype(int)
    remainder = total - counts.sum()
    # Hand the leftover units to the largest fractional parts (ties: first memory first).
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:remainder]] += 1
    return counts
