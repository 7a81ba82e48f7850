"""``load``'s checks (the kind of model a file holds, the loaded population) and the upgrade of earlier versions' files."""

import inspect
import os
import warnings
import zipfile
from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import json_to_data, open_path

from sb3_xddpg.common.budget import StepBudget
from sb3_xddpg.common.learner import has_ddpg_learner
from sb3_xddpg.common.results import UNKNOWN
from sb3_xddpg.common.search import GeneticSearch

# The hybrids' settings added after 0.5.0, each with the behaviour of the versions before it: no critic-guided
# offspring and no pull (0.6.0.dev0 and 0.5.0), the guided share of every generation, the pull decided by the
# champion's held-out mean, the fitness of whole episodes.
HYBRID_SETTINGS_BEFORE: dict[str, Any] = dict(
    guided_fraction=0.0,
    elite_pull=0.0,
    guided_patience=0,
    pull_target="champion",
    guided_steps_per_step=0.0,
    pull_margin=0.0,
    ga_share_bounds=None,
    fitness_horizon=None,
)

# This package's algorithms whose files can be told apart by their data, most specific first.
ALGORITHMS = ("XDDPG", "XTD3", "GA", "AEDDPG", "AETD3")

# What the files of each hold, so which classes load them (the learner's settings come from the file).
CONTENTS = {
    "XDDPG": "population and memories",
    "XTD3": "population and memories",
    "GA": "population",
    "AEDDPG": "memories",
    "AETD3": "memories",
}


def saved_family(data: dict[str, Any]) -> str | None:
    """
    :param data: The data of a zip saved by SB3's ``save``
    :return: Which of :data:`ALGORITHMS` saved it, told by its population, its episodic memory and its learner's
        settings (DDPG's: the DDPG version); None for another SB3 algorithm
    """
    learner = "DDPG" if has_ddpg_learner(data) else "TD3"
    if "population_size" in data:
        return f"X{learner}" if "episodic_buffer_size" in data else "GA"
    if "episodic_buffer_size" in data:
        return f"AE{learner}"
    return None


def class_family(cls: type) -> str | None:
    """
    :param cls: An algorithm class
    :return: The first of :data:`ALGORITHMS` that ``cls`` is or derives from, None if none
    """
    for base in cls.__mro__:
        if base.__module__.startswith("sb3_xddpg.") and base.__name__ in ALGORITHMS:
            return base.__name__
    return None


def _a(name: str) -> str:
    """:return: ``name`` with its article, as it is read out: "a GA", "an XDDPG", "an AEDDPG"."""
    return f"{'an' if name[0] in 'AEIOUX' else 'a'} {name}"


def saved_data(path: Any, custom_objects: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """
    :param path: A zip saved by SB3's ``save`` (a path, with or without its ``.zip``, or a file object)
    :param custom_objects: Saved values to replace, by name, as SB3's ``load`` takes them
    :return: Its ``data`` entry (``{}`` if none, None if unreadable), without SB3's warnings (its ``load`` gives them)
    """
    try:
        file = open_path(path, "r", suffix="zip")
        try:
            with zipfile.ZipFile(file) as archive:
                if "data" not in archive.namelist():
                    return {}
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    return json_to_data(archive.read("data").decode(), custom_objects=custom_objects)
        finally:
            if isinstance(path, str | os.PathLike):
                file.close()  # a file object given stays open, as SB3 leaves it
    except Exception:
        return None


def load_failure_message(data: dict[str, Any] | None, path: Any, cls: type) -> str | None:
    """
    :param data: The file's data (:func:`saved_data`)
    :param path: The file ``load`` was given
    :param cls: The class whose ``load`` was called
    :return: A message naming the file's kind of model and the ``load`` to use; None if ``cls`` loads it or it is unreadable
    """
    if data is None:
        return None
    family, expected = saved_family(data), class_family(cls)
    if family == expected or (family is not None and expected is not None and CONTENTS[family] == CONTENTS[expected]):
        return None
    what = cls.__name__ if expected in (None, cls.__name__) else f"{cls.__name__} ({_a(expected)})"
    if family is None:
        policy = data.get("policy_class")
        policy_name = f"{policy.__module__}.{policy.__name__}" if isinstance(policy, type) else repr(policy)
        return (
            f"{path} holds a model of another SB3 algorithm (its policy is {policy_name}), not one of "
            f"{', '.join(ALGORITHMS)}, so {what} cannot load it: load it with the algorithm that saved it"
        )
    return (
        f"{path} holds {_a(family)} model (what {family} or a subclass of it saves), which {what} cannot load: load it "
        f"with {family}.load, or with the subclass that saved it"
    )


def settings_trained_with(data: dict[str, Any] | None) -> dict[str, Any]:
    """
    :param data: The file's data (:func:`saved_data`)
    :return: The hybrids' settings an earlier version's file lacks, at the values it was trained with (not the defaults)
    """
    if data is None or saved_family(data) not in ("XDDPG", "XTD3"):
        return {}
    return {name: value for name, value in HYBRID_SETTINGS_BEFORE.items() if name not in data}


def check_loaded_population(search: Any, path: Any) -> None:
    """
    :param search: The :class:`~sb3_xddpg.common.search.GeneticSearch` that ``load`` has just restored
    :param path: The file it came from
    :raises ValueError: if the saved population, fitness or champion does not fit ``population_size`` and the policy
    """
    n_params, size = len(search.block_ids), search.settings.population_size
    expected = {
        "population": (search.population, (size, n_params)),
        "population_fitness": (search.fitness, (size,)),
        "champion_params": (search.champion.params, (n_params,)),
    }
    for name, (tensor, shape) in expected.items():
        if tuple(tensor.shape) != shape:
            raise ValueError(
                f"{path}: the saved {name} has shape {tuple(tensor.shape)}, but population_size="
                f"{size} individuals of this policy's {n_params} parameters need {shape}"
            )


def upgrade_saved_attributes(attributes: dict[str, Any]) -> int | None:
    """
    Bring an earlier version's zip, as SB3's ``load`` put it into a model's attributes, to this version's layout,
    one step per version: 0.5.0's ``last_generation_explorer_timesteps``; 0.6.0.dev0's search and budget state on
    the model and its int ``champion_generation``.

    :param attributes: The model's ``__dict__``, changed in place
    :return: The champion's generation a zip held as an int (for the champion once it is made), else None
    """
    if "last_generation_explorer_timesteps" in attributes:
        attributes["explorer_timesteps_at_last_generation"] = attributes.pop("last_generation_explorer_timesteps")
    champion_generation = attributes.pop("champion_generation", None)
    if "search" not in attributes and "ga_rng" in attributes:
        from_0_6_dev(attributes)
    if "search" in attributes:
        upgrade_search(attributes["search"])
    return champion_generation


def upgrade_search(search: GeneticSearch) -> None:
    """
    :param search: A search ``load`` unpickled; what a zip before 0.6.0 lacks gets the earlier behaviour, origins unknown
    """
    state = vars(search)
    state.setdefault("generations_without_guided_elite", 0)
    state.setdefault("generations_since_challenge", 0)
    state.setdefault("origins", np.zeros(0, dtype=np.int8))
    state.setdefault("champion_origin", UNKNOWN)


def restore_champion_generation(search: GeneticSearch, champion_generation: int | None) -> None:
    """
    :param search: The search, set up
    :param champion_generation: What :func:`upgrade_saved_attributes` returned
    """
    if champion_generation is not None:
        search.champion.restore_generation(champion_generation)


def from_0_6_dev(attributes: dict[str, Any]) -> None:
    """
    :param attributes: A model's ``__dict__`` with 0.6.0.dev0's search and budget state, moved to ``search`` and ``budget``
    """
    search = GeneticSearch.__new__(GeneticSearch)
    vars(search).update(generation=attributes.pop("generation"), rng=attributes.pop("ga_rng"))
    budget = StepBudget()
    for name in StepBudget.SAVED:
        if name in attributes:
            setattr(budget, name, attributes.pop(name))
    if "_explorer_episode_steps" in attributes:  # the step counts of its open explorer episodes
        budget.explorer_episode_steps = attributes.pop("_explorer_episode_steps")
    attributes["search"], attributes["budget"] = search, budget


def upgrade_buffer_state(state: dict[str, Any]) -> None:
    """
    Bring a :class:`~sb3_xddpg.SplitReplayBuffer` an earlier version pickled to this version's state (before 0.3.0:
    no non-finite bookkeeping; to 0.5.0: the open episodes as lists, with no running return).

    :param state: What ``__setstate__`` is given, changed in place
    """
    state.setdefault("_spoiled_episodes", set())
    state.setdefault("n_non_finite", {"explorer": 0, "genetic": 0})
    state.setdefault("_warned_non_finite", False)
    state.setdefault("non_finite_fields", set())
    if "_open_returns" not in state:
        episodic = state.get("episodic")
        capacity = episodic.buffer_size if episodic is not None else 0
        open_episodes = state.get("_open_episodes", [])
        state["_open_returns"] = [float(sum(step[3] for step in steps)) for steps in open_episodes]
        state["_open_episodes"] = [deque(steps, maxlen=capacity) for steps in open_episodes]


class CheckedLoadMixin(BaseAlgorithm):
    """SB3's ``load``, refusing a file of another kind of model with a message naming it (:func:`load_failure_message`)."""

    @classmethod
    def load(
        cls,
        path: Any,
        env: Any = None,
        device: Any = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> Any:
        """
        SB3's ``load``, after refusing a file of another kind of model.

        :param path: The file to load (a path, or a file object)
        :param env: The env to run the loaded model in (None: none, as SB3)
        :param device: Device to load onto
        :param custom_objects: Saved values to replace, by name (see SB3); also a setting the file lacks
        :param print_system_info: Whether to print the system info the file was saved with
        :param force_reset: Whether the env is reset before the next ``learn`` (see SB3)
        :param kwargs: Attributes to set on the loaded model (see SB3), over :func:`settings_trained_with`
        :return: The loaded model
        :raises ValueError: if the file holds another kind of model, naming it
        """
        # Checked before SB3's load, which fails deep inside on another kind of model, or completes it with the
        # class's defaults for what the file lacks.
        data = saved_data(path, custom_objects)
        message = load_failure_message(data, path, cls)
        if message is not None:
            raise ValueError(message)
        kwargs = {**settings_trained_with(data), **settings_the_file_lacks(data, custom_objects, cls), **kwargs}
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)


def settings_the_file_lacks(data: dict[str, Any] | None, custom_objects: dict[str, Any] | None, cls: type) -> dict[str, Any]:
    """
    :param data: The file's data (:func:`saved_data`)
    :param custom_objects: What ``load`` was given (SB3 drops a value the file lacks; given here, it wins as a keyword)
    :param cls: The class whose ``load`` was called
    :return: The constructor arguments of ``cls`` in ``custom_objects`` that the file lacks, by name
    """
    if data is None or not custom_objects:
        return {}
    arguments = inspect.signature(cls).parameters
    return {name: value for name, value in custom_objects.items() if name not in data and name in arguments}
