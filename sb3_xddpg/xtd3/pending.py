"""A generation of X-DDPG whose evaluation runs in the workers while the learner trains (``async_generations``)."""

from dataclasses import dataclass

from sb3_xddpg.common.evaluation import PendingEvaluation


@dataclass
class PendingGeneration:
    """
    A generation whose evaluation runs in the workers (``async_generations``) and is folded in later.

    :param evaluation: The handle of its evaluation
    :param injected_index: Row of the injected actor (what ``start_generation`` returned)
    :param n_updates_at_submission: The learner's gradient step count when it was submitted
    :param max_steps: The steps its evaluation and held-out episodes may take (see
        :meth:`~sb3_xddpg.XTD3.run_scheduled_generation`)
    :param explorer_allowance: The explorer steps that may be taken while it runs: the budget left at submission
        less ``max_steps``, so that together they never pass the budget
    :param explorer_timesteps_at_submission: ``explorer_timesteps`` when it was submitted
    """

    evaluation: PendingEvaluation
    injected_index: int | None
    n_updates_at_submission: int
    max_steps: int
    explorer_allowance: int
    explorer_timesteps_at_submission: int

    def allowance_spent(self, explorer_timesteps: int, n_envs: int) -> bool:
        """
        :param explorer_timesteps: The model's ``explorer_timesteps`` now
        :param n_envs: Explorer steps one more step of the VecEnv takes
        :return: Whether one more explorer step would pass ``explorer_allowance``
        """
        return explorer_timesteps - self.explorer_timesteps_at_submission + n_envs > self.explorer_allowance
