"""
The one place where a constructor argument is checked against its range: every error names the parameter, says
what is allowed and shows what was given. A float must be finite (``min([nan]) < 0`` is False, so a range check
alone lets NaN through), an integer must be an ``int`` (not a float, a string or a bool), and nothing is clamped.
"""

import numbers
from typing import Any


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
