from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class GenerationCallback(BaseCallback):
    """
    Drives X-DDPG's genetic search from inside SB3's training loop: after every ``generation_freq`` explorer
    steps it asks the model to run one generation (``model.run_scheduled_generation()``).

    :class:`~sb3_xddpg.XDDPG` adds it after the user's callbacks in ``_setup_learn``, so user callbacks see
    every explorer step and can stop training as usual. It never stops training itself.

    :param generation_freq: Explorer steps (summed over explorers) between two generations (>= 1)
    :param verbose: Verbosity level
    """

    def __init__(self, generation_freq: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if generation_freq < 1:
            raise ValueError(f"generation_freq must be >= 1, got {generation_freq}")
        self.generation_freq = generation_freq

    def _on_step(self) -> bool:
        model: Any = self.model
        model.explorer_timesteps += self.training_env.num_envs
        if model.explorer_timesteps - model.last_generation_explorer_timesteps >= self.generation_freq:
            model.last_generation_explorer_timesteps = model.explorer_timesteps
            model.run_scheduled_generation()
        return True
