"""
What the ``load`` of this package's algorithms says when a file holds another kind of model: which kind it holds,
told from its data (an SB3 zip does not name the class that saved it), in words that hold for subclasses (rl_zoo3's
``ZooGA``, a user's) and for files of other SB3 algorithms, whether SB3's ``load`` failed on the file or would have
filled what the file lacks with defaults (an XDDPG from an AEDDPG's file: a random population, no champion); and
the check that a loaded population fits the model.

A file's kind is what its data holds (a population, an episodic memory, or both) and its learner's settings
(:func:`~sb3_xddpg.common.learner.has_ddpg_learner`: DDPG's, or TD3's). A class loads the files of its own kind and
those of its DDPG or TD3 counterpart, whose learner settings then come from the file, as SB3's ``DDPG.load`` takes a
TD3's file and ``TD3.load`` a DDPG's.
"""

from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_xddpg.common.learner import has_ddpg_learner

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
    :return: Which of :data:`ALGORITHMS` (or a subclass of it) saved it: a population and an episodic memory make
        an XDDPG or an XTD3, a population alone a GA, an episodic memory alone an AEDDPG or an AETD3, the DDPG
        version when the learner's settings are DDPG's (an XTD3 given them saves what an XDDPG saves); None for
        another SB3 algorithm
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


def load_failure_message(path: Any, cls: type) -> str | None:
    """
    Why ``cls.load(path)`` refuses the file, when it holds another kind of model.

    :param path: The file ``load`` was given
    :param cls: The class whose ``load`` was called
    :return: A message naming the kind of model in the file and the ``load`` to use; None when the file holds the
        kind ``cls`` loads (the error is then about something else, and is the one to raise) or cannot be read
    """
    try:
        data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    except Exception:
        return None
    family, expected = saved_family(data or {}), class_family(cls)
    if family == expected or (family is not None and expected is not None and CONTENTS[family] == CONTENTS[expected]):
        return None
    what = cls.__name__ if expected in (None, cls.__name__) else f"{cls.__name__} ({_a(expected)})"
    if family is None:
        policy = (data or {}).get("policy_class")
        policy_name = f"{policy.__module__}.{policy.__name__}" if isinstance(policy, type) else repr(policy)
        return (
            f"{path} holds a model of another SB3 algorithm (its policy is {policy_name}), not one of "
            f"{', '.join(ALGORITHMS)}, so {what} cannot load it: load it with the algorithm that saved it"
        )
    return (
        f"{path} holds {_a(family)} model (what {family} or a subclass of it saves), which {what} cannot load: load it "
        f"with {family}.load, or with the subclass that saved it"
    )


def check_loaded_population(model: Any, path: Any) -> None:
    """
    :param model: A GA, XTD3 or XDDPG that ``load`` has just restored
    :param path: The file it came from
    :raises ValueError: if the saved population, fitness or champion has a shape that does not fit the model's
        ``population_size`` and architecture
    """
    n_params = len(model._block_ids)
    expected = {
        "population": (model.population, (model.population_size, n_params)),
        "population_fitness": (model.population_fitness, (model.population_size,)),
        "champion_params": (model.champion_state.params, (n_params,)),
    }
    for name, (tensor, shape) in expected.items():
        if tuple(tensor.shape) != shape:
            raise ValueError(
                f"{path}: the saved {name} has shape {tuple(tensor.shape)}, but population_size="
                f"{model.population_size} individuals of this policy's {n_params} parameters need {shape}"
            )


if TYPE_CHECKING:
    _Host = BaseAlgorithm
else:
    _Host = object


class CheckedLoadMixin(_Host):
    """SB3's ``load``, refusing a file that holds another kind of model than the class loads, with a message naming
    it (:func:`load_failure_message`)."""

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
        SB3's ``load``.

        :param path: The file to load (a path, or a file object)
        :param env: The env to run the loaded model in (None: none, as SB3)
        :param device: Device to load onto
        :param custom_objects: Saved values to replace, by name (see SB3)
        :param print_system_info: Whether to print the system info the file was saved with
        :param force_reset: Whether the env is reset before the next ``learn`` (see SB3)
        :param kwargs: Attributes to set on the loaded model (see SB3)
        :return: The loaded model
        :raises ValueError: if the file holds another kind of model, naming it; an error SB3 raises for a file of
            the class's own kind is raised as it is
        """
        try:
            model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        except Exception as error:
            # SB3 fails deep inside (or GA refuses another algorithm's policy) when the file holds another kind of
            # model: say which. Any other failure is raised as it is.
            message = load_failure_message(path, cls)
            if message is None:
                raise
            raise ValueError(message) from error
        # SB3 also loads a file that lacks what the class keeps, leaving the defaults in its place.
        message = load_failure_message(path, cls)
        if message is not None:
            raise ValueError(message)
        return model
