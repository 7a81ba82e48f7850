from collections.abc import Callable, Iterator
from typing import Any, Protocol, cast

from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    EventCallback,
    ProgressBarCallback,
)
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_xddpg.common.notices import warn


def as_callback(callback: MaybeCallback) -> BaseCallback | None:
    """
    :param callback: What the user passed to ``learn`` (None, a callback, a list of them, or a function)
    :return: One callback for it, as SB3's ``_init_callback`` builds it but not initialised, or None
    """
    if isinstance(callback, list):
        return CallbackList(callback)
    if callback is not None and not isinstance(callback, BaseCallback):
        return ConvertCallback(callback)
    return callback


class GenerationHost(Protocol):
    """What :class:`GenerationCallback` needs of its model (:class:`~sb3_xddpg.XDDPG` provides it)."""

    def generation_due(self) -> bool:
        """:return: Whether ``generation_freq`` explorer steps have passed since the last generation."""

    def run_scheduled_generation(self) -> Any:
        """Run (or, asynchronously, submit) one generation."""

    total_timesteps: int

    def final_challenge_due(self) -> bool:
        """:return: Whether the final challenge of the champion is to be played now (the deployed-policy rule)."""

    def play_final_challenge(self, total_timesteps: int) -> Any:
        """Play the final challenge of the champion."""


class GenerationCallback(BaseCallback):
    """Runs X-DDPG's generations and its final challenge from SB3's loop, at the end of each rollout."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        model = cast(GenerationHost, self.model)  # BaseCallback types its model as a BaseAlgorithm
        if model.generation_due():
            model.run_scheduled_generation()
        if model.final_challenge_due():
            model.play_final_challenge(model.total_timesteps)


class EnvStepCallback(EventCallback):
    """
    Calls ``callback.on_step()`` once per ``n_envs`` environment steps since the last call, so that step-counted
    callbacks of a GA (called once per generation) count environment steps.

    :param callback: The callback(s) to forward to
    """

    def __init__(self, callback: BaseCallback) -> None:
        super().__init__(callback)
        self._forwarded_timesteps = 0

    def _on_training_start(self) -> None:
        self._forwarded_timesteps = self.model.num_timesteps
        super()._on_training_start()

    def _on_step(self) -> bool:
        n_envs = self.model.n_envs
        n_calls = (self.model.num_timesteps - self._forwarded_timesteps) // n_envs
        self._forwarded_timesteps += n_calls * n_envs
        for _ in range(n_calls):
            if not self._on_event():
                return False
        return True

    def _on_training_end(self) -> None:
        if self.callback is not None:
            self.callback.on_training_end()


def all_callbacks(
    callback: BaseCallback | None, inside: Callable[[BaseCallback], bool] = lambda _: True
) -> Iterator[BaseCallback]:
    """
    :param callback: A callback tree
    :param inside: Whether to walk into a callback's children
    :return: ``callback`` and every callback inside it (lists, event callbacks, ``EvalCallback``'s new-best one)
    """
    if callback is None:
        return
    yield callback
    if not inside(callback):
        return
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from all_callbacks(child, inside)
    if isinstance(callback, EventCallback):
        yield from all_callbacks(callback.callback, inside)
    if isinstance(callback, EvalCallback):
        yield from all_callbacks(callback.callback_on_new_best, inside)


def find_progress_bar(callback: BaseCallback | None) -> ProgressBarCallback | None:
    """:param callback: A callback tree
    :return: The ProgressBarCallback inside ``callback``, if any"""
    return next((c for c in all_callbacks(callback) if isinstance(c, ProgressBarCallback)), None)


def _step_counted(callback: BaseCallback | None) -> Iterator[tuple[BaseCallback, str, int]]:
    """:return: ``callback``'s step-counted callbacks called at each step, with their frequency's name and value"""
    for found in all_callbacks(callback, lambda c: not isinstance(c, EnvStepCallback | EvalCallback)):
        if isinstance(found, CheckpointCallback):
            yield found, "save_freq", found.save_freq
        elif isinstance(found, EvalCallback):
            yield found, "eval_freq", found.eval_freq


def warn_generation_counted_frequencies(callback: BaseCallback, n_generations: int | None, budget: int) -> None:
    """
    Warn about each ``CheckpointCallback`` / ``EvalCallback`` of a GA's ``learn`` whose frequency exceeds its generations.

    :param callback: The callbacks ``learn`` runs
    :param n_generations: The generations the budget is expected to allow, None if unknown (no warning)
    :param budget: The environment steps of this ``learn``
    """
    if n_generations is None:
        return
    for found, name, freq in _step_counted(callback):
        if freq > max(n_generations, 1):
            warn(
                f"GA calls callbacks once per generation, so {type(found).__name__}({name}={freq}) counts "
                f"generations, and learn({budget}) runs about {n_generations}: it would never act. Wrap it in "
                f"sb3_xddpg.EnvStepCallback to count environment steps, or give {name} in generations."
            )
