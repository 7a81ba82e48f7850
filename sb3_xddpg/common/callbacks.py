from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_xddpg.common.checks import check_int


def as_callback(callback: MaybeCallback) -> BaseCallback | None:
    """
    One callback object for what ``learn`` accepts (None, a callback, a list of them, or a function), as SB3's
    ``_init_callback`` would build it, so that it can be wrapped before SB3 sees it.

    :param callback: What the user passed to ``learn``
    :return: The equivalent single callback, or None
    """
    if isinstance(callback, list):
        return CallbackList(callback)
    if callback is not None and not isinstance(callback, BaseCallback):
        return ConvertCallback(callback)
    return callback


class GenerationCallback(BaseCallback):
    """
    Drives X-DDPG's genetic search from inside SB3's training loop: after every ``generation_freq`` explorer
    steps it asks the model to run one generation (``model.run_scheduled_generation()``).

    :class:`~sb3_xddpg.XDDPG` wraps the user's callback(s) in it in ``_setup_learn``: on every explorer step
    the user's callbacks run first, and a generation runs only if none of them asked to stop training. The
    wrapped callback receives every event (training start and end, rollout start and end, locals).

    :param generation_freq: Explorer steps (summed over explorers) between two generations (>= 1)
    :param callback: The user's callback, called before the generation logic on every step
    :param verbose: Verbosity level
    """

    def __init__(self, generation_freq: int, callback: BaseCallback | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        check_int("generation_freq", generation_freq, low=1)
        self.generation_freq = generation_freq
        self.callback = callback

    def _init_callback(self) -> None:
        if self.callback is not None:
            self.callback.init_callback(self.model)

    def _on_training_start(self) -> None:
        if self.callback is not None:
            self.callback.on_training_start(self.locals, self.globals)

    def _on_rollout_start(self) -> None:
        if self.callback is not None:
            self.callback.on_rollout_start()

    def _on_step(self) -> bool:
        if self.callback is not None and not self.callback.on_step():
            return False
        model: Any = self.model
        model.explorer_timesteps += self.training_env.num_envs
        if model.explorer_timesteps - model.last_generation_explorer_timesteps >= self.generation_freq:
            model.last_generation_explorer_timesteps = model.explorer_timesteps
            try:
                model.run_scheduled_generation()
            except BaseException:
                # SB3 calls on_step before it stores the step: that transition is lost, and _last_obs is left before
                # it. Without a reset the next learn() would store a transition spanning two env steps.
                model._last_obs = None
                raise
        return True

    def _on_rollout_end(self) -> None:
        if self.callback is not None:
            self.callback.on_rollout_end()

    def _on_training_end(self) -> None:
        if self.callback is not None:
            self.callback.on_training_end()

    def update_child_locals(self, locals_: dict[str, Any]) -> None:
        if self.callback is not None:
            self.callback.update_locals(locals_)
