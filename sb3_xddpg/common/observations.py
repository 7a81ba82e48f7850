"""Observations of a Box space (an array) or a Dict space (a dict of arrays), and the operations on either, key by key."""

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_obs_shape

Observations = np.ndarray | dict[str, np.ndarray]


def map_observations(function: Callable[..., np.ndarray], *observations: Any) -> Any:
    """
    :param function: Applied to arrays (to the arrays of one key at a time for dicts)
    :param observations: Arrays, or dicts of arrays with the same keys
    :return: ``function(*observations)``, key by key for dicts
    """
    first = observations[0]
    if isinstance(first, dict):
        return {key: function(*(obs[key] for obs in observations)) for key in first}
    return function(*observations)


def index_observations(observations: Any, index: Any) -> Any:
    """:return: ``observations[index]`` (key by key for dicts)"""
    return map_observations(lambda array: array[index], observations)


def concatenate_observations(parts: list[Any]) -> Any:
    """:return: The parts concatenated along their first axis (key by key for dicts)"""
    return map_observations(lambda *arrays: np.concatenate(arrays), *parts)


def stack_observations(observations: list[Any], dtype: Any = None) -> Any:
    """:return: Single observations stacked into one batch (key by key for dicts), of ``dtype`` if given"""
    if isinstance(observations[0], dict):
        return {key: np.asarray([obs[key] for obs in observations], dtype=dtype) for key in observations[0]}
    return np.asarray(observations, dtype=dtype)


def observation_arrays(observations: Any) -> list[np.ndarray]:
    """:return: The arrays an observation batch is made of (one per key for dicts)"""
    return list(observations.values()) if isinstance(observations, dict) else [observations]


def observation_dtype(space: spaces.Space) -> np.dtype:
    """:return: The type a space's observations are recorded in: the space's own, as SB3's buffers store them (else float32)"""
    return np.dtype(space.dtype) if space.dtype is not None else np.dtype(np.float32)


def observation_shape(space: spaces.Space) -> tuple[int, ...]:
    """:return: The shape one observation of a space (not a Dict) is recorded in: SB3's ``get_obs_shape``"""
    shape = get_obs_shape(space)
    assert isinstance(shape, tuple), f"{space} has no single shape"
    return shape


def empty_observations(space: spaces.Space, leading: tuple[int, ...]) -> Observations:
    """
    :param space: A space SB3's off-policy algorithms observe (Box, Discrete, MultiDiscrete, MultiBinary, or a Dict)
    :param leading: The leading axes (e.g. time and env)
    :return: Zeros of shape ``leading + observation_shape(space)``, in :func:`observation_dtype` (a dict for a Dict)
    """
    if isinstance(space, spaces.Dict):
        return {key: _zeros(sub, leading) for key, sub in space.spaces.items()}
    return _zeros(space, leading)


def _zeros(space: spaces.Space, leading: tuple[int, ...]) -> np.ndarray:
    return np.zeros((*leading, *observation_shape(space)), dtype=observation_dtype(space))
