"""
The one place where a constructor argument is checked against its range: every error names the parameter, says
what is allowed and shows what was given. A float must be finite (``min([nan]) < 0`` is False, so a range check
alone lets NaN through), an integer must be an ``int`` (not a float, a string or a bool), a flag must be a bool,
and nothing is clamped.
"""

import numbers
from typing import Any, overload

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.type_aliases import GymEnv


class UnsupportedSpaceError(ValueError, AssertionError):
    """
    An env whose space the algorithm does not support. A ``ValueError``, as every bad input to this package, and an
    ``AssertionError``, what SB3's algorithms raise for an unsupported space, so that code written for either
    catches it.
    """


@overload
def check_box_action_space(env: None, verbose: int) -> None: ...


@overload
def check_box_action_space(env: GymEnv | str, verbose: int) -> GymEnv: ...


def check_box_action_space(env: GymEnv | str | None, verbose: int) -> GymEnv | None:
    """
    :param env: The algorithm's ``env`` argument (None: nothing to check)
    :param verbose: Verbosity of ``maybe_make_env``
    :return: ``env``, made if it was an id, after checking that its action space is a Box
    :raises UnsupportedSpaceError: if it is not
    """
    if env is None:
        return None
    env = maybe_make_env(env, verbose)
    if not isinstance(env.action_space, spaces.Box):
        raise UnsupportedSpaceError(
            f"The action space must be a gymnasium.spaces.Box (continuous actions), got {env.action_space}"
        )
    return env


def _interval(low: float | None, high: float | None, high_open: bool) -> str:
    if low is not None and high is not None:
        return f"in [{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f">= {low}"
    if high is not None:
        return f"{'<' if high_open else '<='} {high}"
    return "any value"


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :param low: Smallest allowed value (None: no bound)
    :param high: Largest allowed value (None: no bound)
    :raises ValueError: unless ``value`` is an integer (a Python or numpy int, not a bool) within the bounds
    """
    valid = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not valid or (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be an integer {_interval(low, high, False)}, got {value!r}")


def check_bool(name: str, value: Any) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :raises ValueError: unless ``value`` is a bool (Python's or numpy's), so that a string such as ``"False"`` is
        not taken for True
    """
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")


def check_float(name: str, value: Any, low: float | None = None, high: float | None = None, high_open: bool = False) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :param low: Smallest allowed value (None: no bound)
    :param high: Largest allowed value (None: no bound)
    :param high_open: Whether ``high`` itself is excluded
    :raises ValueError: unless ``value`` is a finite real number (not a bool) within the bounds
    """
    valid = isinstance(value, numbers.Real) and not isinstance(value, bool) and abs(float(value)) < float("inf")
    if valid:
        value = float(value)
        valid = (low is None or value >= low) and (high is None or (value < high if high_open else value <= high))
    if not valid:
        raise ValueError(f"{name} must be a finite number {_interval(low, high, high_open)}, got {value!r}")
