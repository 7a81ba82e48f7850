from typing import Any, Protocol, cast

from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback


def as_callback(callback: MaybeCallback) -> BaseCallback | None:
    """
    One callback object for what ``learn`` accepts (None, a callback, a list of them, or a function), as SB3's
    ``_init_callback`` would build it.

    :param callback: What the user passed to ``learn``
    :return: The equivalent single callback, or None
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

    _total_timesteps: int

    def final_challenge_due(self, total_timesteps: int) -> bool:
        """:return: Whether the final challenge of the champion is to be played now (the deployed-policy rule)."""

    def play_final_challenge(self, total_timesteps: int) -> Any:
        """Play the final challenge of the champion."""


class GenerationCallback(BaseCallback):
    """
    Drives X-DDPG's genetic search from inside SB3's training loop. :class:`~sb3_xddpg.XDDPG` puts it in the
    ``CallbackList`` SB3 builds, after the user's callbacks, and it acts at the end of each rollout: once
    ``generation_freq`` explorer steps have passed since the last generation, it runs one
    (``model.run_scheduled_generation()``).

    The end of a rollout is the point where both guarantees hold: SB3 calls ``on_rollout_end`` after it stored the
    rollout's transitions (so a generation sees them, and one that fails loses none), and not at all when a callback
    stopped training (so no generation runs then). Near the end of the budget it also plays the final challenge of
    the champion (``model.play_final_challenge``, once ``model.final_challenge_due``).
    """

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        model = cast(GenerationHost, self.model)  # BaseCallback types its model as a BaseAlgorithm
        if model.generation_due():
            model.run_scheduled_generation()
        if model.final_challenge_due(model._total_timesteps):
            model.play_final_challenge(model._total_timesteps)
