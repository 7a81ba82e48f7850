"""The checks of the algorithms' arguments: each error names the parameter, what is allowed and what was given."""

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, overload

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.type_aliases import GymEnv


class UnsupportedSpaceError(ValueError, AssertionError):
    """An env whose space the algorithm does not support: a ``ValueError``, and an ``AssertionError`` as in SB3."""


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


def _interval(low: float | None, high: float | None, high_open: bool, low_open: bool = False) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low}"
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


def check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :param allowed: The values it may take
    :raises ValueError: unless ``value`` is one of ``allowed``
    """
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def check_bool(name: str, value: Any) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :raises ValueError: unless ``value`` is a bool (Python's or numpy's; a string such as ``"False"`` is not)
    """
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")


def check_float(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    high_open: bool = False,
    low_open: bool = False,
) -> None:
    """
    :param name: The parameter's name, as the user spells it
    :param value: What the user gave
    :param low: Smallest allowed value (None: no bound)
    :param high: Largest allowed value (None: no bound)
    :param high_open: Whether ``high`` itself is excluded
    :param low_open: Whether ``low`` itself is excluded (``low=0.0, low_open=True``: a positive number)
    :raises ValueError: unless ``value`` is a finite real number (not a bool) within the bounds
    """
    valid = isinstance(value, numbers.Real) and not isinstance(value, bool) and abs(float(value)) < float("inf")
    if valid:
        value = float(value)
        above = low is None or (value > low if low_open else value >= low)
        valid = above and (high is None or (value < high if high_open else value <= high))
    if not valid:
        raise ValueError(f"{name} must be a finite number {_interval(low, high, high_open, low_open)}, got {value!r}")


def check_total_timesteps(total_timesteps: Any) -> int:
    """
    :param total_timesteps: What ``learn`` was given: an integer, or an integral float such as ``1e5``, as SB3 takes it
    :return: It as an int
    :raises ValueError: unless it is a whole number >= 0 (not a bool, a NaN or an infinity), naming ``total_timesteps``
    """
    valid = isinstance(total_timesteps, numbers.Real) and not isinstance(total_timesteps, bool | np.bool_)
    if valid and not isinstance(total_timesteps, numbers.Integral):
        valid = math.isfinite(float(total_timesteps)) and float(total_timesteps).is_integer()
    if not valid or total_timesteps < 0:
        raise ValueError(
            f"total_timesteps must be a whole number of environment steps >= 0 (an int, or a float such as 1e5), "
            f"got {total_timesteps!r}"
        )
    return int(total_timesteps)


def elite_count(elite_fraction: float, population_size: int) -> int:
    """
    :param elite_fraction: The share of the population kept unchanged
    :param population_size: The individuals
    :return: The elites, ``round(elite_fraction * population_size)`` (the one place it is written)
    """
    return round(elite_fraction * population_size)


def check_ga_args(args: Mapping[str, Any]) -> None:
    """
    Validate the genetic ones of :data:`GA_ARGUMENTS` (their ranges: see GA's or XDDPG's docstring).

    :param args: Their values by name (a constructor's ``locals()``, or ``vars(model)``)
    :raises ValueError: naming the offending parameter and the allowed range
    """
    population_size, elite_fraction, champion_budget = args["population_size"], args["elite_fraction"], args["champion_budget"]
    check_int("population_size", population_size, low=2)
    check_int("n_eval_episodes", args["n_eval_episodes"], low=1)
    check_float("elite_fraction", elite_fraction, 0.0, 1.0, high_open=True)
    n_elites = elite_count(elite_fraction, population_size)
    if n_elites >= population_size:
        raise ValueError(
            f"elite_fraction={elite_fraction} keeps round({elite_fraction} * {population_size}) = {n_elites} elites "
            f"out of population_size={population_size}, leaving no offspring: it must keep fewer than population_size"
        )
    check_int("tournament_size", args["tournament_size"], 1, population_size)
    check_float("crossover_prob", args["crossover_prob"], 0.0, 1.0)
    check_float("mutation_sigma", args["mutation_sigma"], low=0.0)
    check_float("mutation_rate", args["mutation_rate"], 0.0, 1.0)
    check_int("n_champion_candidates", args["n_champion_candidates"], 1, population_size)
    check_int("champion_eval_episodes", args["champion_eval_episodes"], low=0)
    check_float("champion_budget", champion_budget, 0.0, 1.0)
    if champion_budget == 0.0:
        raise ValueError(
            "champion_budget must be a finite number in (0, 1], got 0.0: to play no held-out episode, choose the champion "
            "by the highest scalar fitness with champion_eval_episodes=0"
        )
    check_bool("common_random_numbers", args["common_random_numbers"])


@dataclass(frozen=True)
class GASettings:
    """The GA's arguments (:data:`GA_ARGUMENTS`) as the genetic search and the step budget read them, checked once."""

    population_size: int
    n_eval_episodes: int
    elite_fraction: float
    tournament_size: int
    crossover_prob: float
    mutation_sigma: float
    mutation_rate: float
    n_champion_candidates: int
    champion_eval_episodes: int
    champion_budget: float
    common_random_numbers: bool
    population_env: Any
    evaluator: str
    n_eval_workers: int | None
    eval_timeout: float | None

    @classmethod
    def from_args(cls, args: Mapping[str, Any]) -> "GASettings":
        """
        :param args: The GA's arguments by name (a constructor's ``locals()``, or ``vars(model)``)
        :return: Them, checked (:func:`check_ga_args`; the evaluator's settings are the evaluator's to check)
        :raises ValueError: naming the offending parameter and the allowed range
        """
        check_ga_args(args)
        return cls(**{field.name: args[field.name] for field in fields(cls)})

    @property
    def n_elites(self) -> int:
        """The individuals that survive a generation unchanged: ``round(elite_fraction * population_size)``."""
        return elite_count(self.elite_fraction, self.population_size)


#: The GA's arguments, shared by GA and XDDPG (both constructors take them), in the constructors' order. The model
#: stores each under its own name (SB3's ``load`` and rl_zoo3 read them there); :func:`check_ga_args` checks the
#: genetic ones, and :func:`~sb3_xddpg.common.evaluation.check_evaluator_args` the last three.
GA_ARGUMENTS = tuple(field.name for field in fields(GASettings))
#: The default ``mutation_sigma`` of GA, XTD3 and XDDPG, the one source of their constructors' default (the zoo
#: configs repeat it; tests/test_layout.py checks that they agree).
MUTATION_SIGMA = 0.3
PULL_TARGETS = ("champion", "duel", "elite")
"""What X-DDPG's ``elite_pull`` may pull the learner toward (its ``pull_target``)."""

#: The largest ``prescreen_candidates``: a generation holds ``n_offspring * prescreen_candidates`` children at once
#: (with 400-300 hidden units and 8 offspring, 100 candidates take 400 MB); PGPS screens a few per row.
MAX_PRESCREEN_CANDIDATES = 100
#: The largest ``guided_steps``: each guided row takes them one after the other before the generation is evaluated
#: (CEM-RL's rows take about a generation's environment steps, some thousands).
MAX_GUIDED_STEPS = 100_000
#: The largest ``guided_steps_per_step``: CEM-RL's guided actors take one step per env step of the last generation.
MAX_GUIDED_STEPS_PER_STEP = 10.0
#: The largest ``guided_patience``, in generations: a patience longer than a run's generations is never reached, the
#: same as 0 (which says so).
MAX_GUIDED_PATIENCE = 1_000
#: The largest ``fitness_horizon``: steps of an evaluation episode before the critic finishes it.
MAX_FITNESS_HORIZON = 100_000


def check_generation_freq_bounds(bounds: Any, generation_freq: int) -> tuple[int, int] | None:
    """
    :param bounds: X-DDPG's ``generation_freq_bounds`` as given: None or two integers ``low <= generation_freq <= high``
    :param generation_freq: The explorer steps before the second generation
    :return: The bounds as a tuple of ints, or None
    :raises ValueError: if they are not such a pair
    """
    if bounds is None:
        return None
    if isinstance(bounds, str) or len(bounds) != 2:
        raise ValueError(f"generation_freq_bounds must be None or (low, high), got {bounds!r}")
    low, high = bounds
    check_int("generation_freq_bounds[0]", low, low=1)
    check_int("generation_freq_bounds[1]", high, low=1)
    if not low <= generation_freq <= high:
        raise ValueError(
            f"generation_freq_bounds=({low}, {high}) must hold generation_freq={generation_freq}: "
            "low <= generation_freq <= high"
        )
    return int(low), int(high)


def check_async_settings(async_generations: bool, evaluator: str) -> None:
    """
    :param async_generations: X-DDPG's ``async_generations``
    :param evaluator: The algorithm's ``evaluator``
    :raises ValueError: if ``async_generations`` is not a bool, or is True with an evaluator without workers
    """
    check_bool("async_generations", async_generations)
    if async_generations and evaluator == "in_process":
        raise ValueError(
            "async_generations=True needs an evaluator with workers: evaluator='processes', 'ray' or 'auto' "
            "(worker processes), got evaluator='in_process'"
        )


def check_copy_margin(copy_margin: Any) -> None:
    """
    :param copy_margin: X-DDPG's ``copy_margin``
    :raises ValueError: unless it is None or a finite number >= 0
    """
    valid = isinstance(copy_margin, numbers.Real) and not isinstance(copy_margin, bool | np.bool_)
    if copy_margin is not None and not (valid and 0.0 <= float(copy_margin) < float("inf")):
        raise ValueError(f"copy_margin must be None (no hard copy) or a finite number >= 0.0, got {copy_margin!r}")


def check_ga_share_bounds(bounds: Any, generation_freq_bounds: Any) -> tuple[float, float] | None:
    """:return: ``ga_share_bounds`` as floats, or None; refused with ``generation_freq_bounds`` (both adapt one interval)"""
    if bounds is None:
        return None
    valid = isinstance(bounds, tuple | list) and len(bounds) == 2
    valid = valid and all(isinstance(b, numbers.Real) and not isinstance(b, bool | np.bool_) for b in bounds)
    if not (valid and 0.0 < float(bounds[0]) <= float(bounds[1]) < 1.0):
        raise ValueError(f"ga_share_bounds must be None or (low, high) with 0 < low <= high < 1, got {bounds!r}")
    if generation_freq_bounds is not None:
        raise ValueError(
            "ga_share_bounds and generation_freq_bounds both adapt the interval between generations: give one, "
            f"got ga_share_bounds={bounds!r} and generation_freq_bounds={generation_freq_bounds!r}"
        )
    return float(bounds[0]), float(bounds[1])


def check_pull_margin(pull_margin: Any, pull_target: Any) -> None:
    """Refuse a ``pull_margin`` below 0, and above 0 for a ``pull_target`` without a duel (not ``"duel"``)."""
    check_float("pull_margin", pull_margin, low=0.0)
    if pull_margin > 0 and pull_target != "duel":
        raise ValueError(
            f"pull_margin={pull_margin!r} is a lead in the held-out duel, which only pull_target='duel' follows: "
            f"use pull_target='duel' or pull_margin=0, got pull_target={pull_target!r}"
        )


def check_xtd3_args(args: Mapping[str, Any]) -> tuple[int, int] | None:
    """
    Validate X-DDPG's own arguments (XTD3's and XDDPG's; the GA's are :func:`check_ga_args`'s).

    :param args: Their values by name (the constructor's ``locals()``, or ``vars(model)``)
    :return: ``generation_freq_bounds`` as a tuple of ints, or None
    :raises ValueError: naming the offending parameter and what is allowed
    """
    generation_freq = args["generation_freq"]
    check_int("generation_freq", generation_freq, low=1)
    bounds = check_generation_freq_bounds(args["generation_freq_bounds"], generation_freq)
    check_float("genetic_updates_per_step", args["genetic_updates_per_step"], low=0.0)
    check_float("guided_fraction", args["guided_fraction"], 0.0, 1.0)
    check_int("guided_steps", args["guided_steps"], 1, MAX_GUIDED_STEPS)
    check_float("guided_steps_per_step", args["guided_steps_per_step"], 0.0, MAX_GUIDED_STEPS_PER_STEP)
    check_float("guided_learning_rate", args["guided_learning_rate"], low=0.0, low_open=True)
    check_int("guided_patience", args["guided_patience"], 0, MAX_GUIDED_PATIENCE)
    check_float("elite_pull", args["elite_pull"], 0.0, 1.0)
    check_choice("pull_target", args["pull_target"], PULL_TARGETS)
    check_pull_margin(args["pull_margin"], args["pull_target"])
    check_copy_margin(args["copy_margin"])
    check_ga_share_bounds(args["ga_share_bounds"], args["generation_freq_bounds"])
    check_int("prescreen_candidates", args["prescreen_candidates"], 1, MAX_PRESCREEN_CANDIDATES)
    if args["fitness_horizon"] is not None:
        check_int("fitness_horizon (or None: whole episodes)", args["fitness_horizon"], 1, MAX_FITNESS_HORIZON)
    check_async_settings(args["async_generations"], args["evaluator"])
    return bounds
