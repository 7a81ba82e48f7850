"""
Counting environment steps, and the budget rule of GA and XDDPG, in one place: one rule decides what
``num_timesteps``, ``explorer_timesteps`` and the progress bar show, and when a generation, a challenge of the
champion or the final challenge may take steps.

- **Counting.** ``num_timesteps`` counts every environment step: SB3 counts the explorers' (XDDPG), and
  :meth:`BudgetMixin._count_evaluation_steps` the evaluations' (the population's and the held-out episodes'),
  the one place that does. ``eval_timesteps`` and ``held_out_timesteps`` hold the evaluations' part,
  ``explorer_timesteps`` is the rest, and the progress bar of ``learn(progress_bar=True)`` shows every step of
  the ``learn`` call (``num_timesteps`` less its value at the start).
- **The rule.** :meth:`BudgetMixin.generation_can_start` and :meth:`BudgetMixin.generation_fits_budget`
  (generations), :meth:`BudgetMixin._champion_budget_allows` (the champion's share, ``champion_budget``),
  :meth:`BudgetMixin.generation_budget` and :meth:`BudgetMixin.final_challenge_due` (the final challenge's
  reserve), :func:`async_evaluation_steps` (X-DDPG's asynchronous split).
"""

from collections import deque
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback, EventCallback, ProgressBarCallback
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.evaluation import PopulationRollout

if TYPE_CHECKING:
    _Host = BaseAlgorithm
else:
    _Host = object


class BudgetMixin(_Host):
    """
    The step counts and the budget rule, a base of :class:`~sb3_xddpg.common.evolution.EvolutionMixin` (whose
    state it reads: the GA's arguments, ``champion_state`` and ``final_challenge``).

    Its counters are saved with the model: ``eval_timesteps`` and ``held_out_timesteps`` (reset with
    ``num_timesteps``), ``last_generation_timesteps`` (the steps the last generation took, the next one's expected
    cost) and ``longest_episode`` (the longest episode a whole generation played, the price of a held-out episode
    in the final challenge).
    """

    eval_timesteps: int
    held_out_timesteps: int
    last_generation_timesteps: int
    longest_episode: int
    explorer_episode_lengths: deque[int]
    _explorer_episode_steps: np.ndarray
    _progress_bar: ProgressBarCallback | None
    _callbacks: list[BaseCallback]
    # Read from the evolution's state:
    population_size: int
    n_eval_episodes: int
    n_champion_candidates: int
    champion_eval_episodes: int
    champion_budget: float
    champion_state: Champion
    final_challenge: Any

    def _init_step_counters(self) -> None:
        """The counters, here only: ``load`` restores the saved ones after this and before ``_setup_model``."""
        self.eval_timesteps = 0
        self.held_out_timesteps = 0
        self.last_generation_timesteps = 0
        self.longest_episode = 0
        self.explorer_episode_lengths = deque(maxlen=100)
        self._explorer_episode_steps = np.zeros(0, dtype=np.int64)
        self._progress_bar = None
        self._callbacks = []

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        """SB3's, with the evaluations' counts reset along with ``num_timesteps``; each ``learn`` call keeps the steps
        of its own final challenge until it is played."""
        if reset_num_timesteps:
            self._reset_step_counters()
        if reset_num_timesteps or self._last_obs is None:  # SB3 resets the envs: new episodes begin
            self._explorer_episode_steps = np.zeros(self.n_envs, dtype=np.int64)
        self.final_challenge = None
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._progress_bar = find_progress_bar(callback)
        self._callbacks = list(all_callbacks(callback))
        return total_timesteps, callback

    def _reset_step_counters(self) -> None:
        """What ``learn(..., reset_num_timesteps=True)`` resets with ``num_timesteps``: the evaluations' step counts."""
        self.eval_timesteps = 0
        self.held_out_timesteps = 0

    def _count_evaluation_steps(self, n_population: int, n_held_out: int) -> None:
        """
        Count evaluation steps, the one place that does: every one is an environment step of ``num_timesteps``,
        which the progress bar and the ``num_timesteps`` of every callback of ``learn`` follow at once (SB3 sets a
        callback's at each ``on_step``, and evaluation steps come between two, or after the last).

        :param n_population: Steps of the population's evaluation (scalar fitness)
        :param n_held_out: Steps of held-out episodes (the champion rule)
        """
        self.eval_timesteps += n_population + n_held_out
        self.held_out_timesteps += n_held_out
        self.num_timesteps += n_population + n_held_out
        self._show_progress()
        for callback in self._callbacks:
            callback.num_timesteps = self.num_timesteps

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """SB3's, called at every explorer step; the lengths of the explorers' episodes that ``dones`` ends join
        ``explorer_episode_lengths`` (the last 100, saved with the model), whatever wrappers the env has."""
        super()._update_info_buffer(infos, dones)
        if dones is None:
            return
        self._explorer_episode_steps += 1
        for i in np.flatnonzero(dones):
            self.explorer_episode_lengths.append(int(self._explorer_episode_steps[i]))
            self._explorer_episode_steps[i] = 0

    @property
    def explorer_timesteps(self) -> int:
        """Environment steps of the explorers: ``num_timesteps`` but the evaluations' ``eval_timesteps`` (0 for a GA)."""
        return self.num_timesteps - self.eval_timesteps

    def _show_progress(self) -> None:
        """
        Show every environment step of this ``learn`` on its progress bar. SB3's ``ProgressBarCallback`` adds
        ``n_envs`` at each ``on_step`` (an explorer step of XDDPG, but a whole generation of GA): this sets the bar to
        ``num_timesteps`` less its value when ``learn`` started, whatever it added.
        """
        bar = self._progress_bar
        if bar is not None:
            bar.pbar.update(self.num_timesteps - self._num_timesteps_at_start - bar.pbar.n)

    def steps_left(self, total_timesteps: int) -> int:
        """:return: Environment steps left in ``learn``'s budget (``total_timesteps``, SB3's ``_total_timesteps``)"""
        return total_timesteps - self.num_timesteps

    def generation_can_start(self, total_timesteps: int) -> bool:
        """
        The budget rule of GA and XDDPG, in three parts. (1) A generation may start only while the budget left holds
        a step for each of its evaluation episodes. (2) Every generation, the first included, takes at most the
        steps left (``max_steps`` of :meth:`run_generation` is :meth:`steps_left`): its episodes are truncated to
        fit, so ``num_timesteps`` never passes ``total_timesteps``, and a generation truncated that way changes
        neither the population nor the champion (a cut episode is no finished episode for fitness). So the GA
        evolves until the budget is spent, its last generation truncated, and ends within one step per evaluation
        episode of ``total_timesteps``. (3) XDDPG's explorers use the steps a truncated generation would waste: its
        generations also need :meth:`generation_fits_budget`.

        :param total_timesteps: The budget ``learn`` works to
        :return: Whether a generation may start now
        """
        return self.steps_left(total_timesteps) >= self.population_size * self.n_eval_episodes

    def generation_fits_budget(self, total_timesteps: int) -> bool:
        """
        Part (3) of the budget rule (:meth:`generation_can_start`): a generation of XDDPG starts only if it can and
        its :meth:`expected_generation_cost` is known and fits the steps left (with no estimate, a generation
        could eat the budget: none starts until one is known). The explorers take the steps a skipped generation
        leaves.

        :param total_timesteps: The budget ``learn`` works to
        :return: Whether a generation fits the budget now
        """
        cost = self.expected_generation_cost()
        fits = cost is not None and cost <= self.steps_left(total_timesteps)
        return fits and self.generation_can_start(total_timesteps)

    def expected_generation_cost(self) -> int | None:
        """
        :return: The environment steps the next generation is expected to take: the previous generation's
            (``last_generation_timesteps``, saved with the model); before a model's first generation,
            :attr:`episodes_per_generation` times the mean length of the explorers' finished episodes
            (``explorer_episode_lengths``), or before any has finished times the env's ``TimeLimit``
            (:func:`episode_step_limit`); None when none of these is known (an env whose episodes have no limit)
        """
        if self.last_generation_timesteps > 0:
            return self.last_generation_timesteps
        lengths = self.explorer_episode_lengths
        length = float(np.mean(lengths)) if lengths else episode_step_limit(self.env)
        if length is None:
            return None
        return int(np.ceil(length * self.episodes_per_generation))

    @property
    def episodes_per_generation(self) -> int:
        """
        The most episodes the next generation plays: ``n_eval_episodes`` per individual, then
        ``champion_eval_episodes`` for each challenger, twice for the champion if there is one, and once for a new
        champion (see :meth:`challenge_champion`).
        """
        contestants = self.n_champion_candidates + 1 + (2 if self.champion_state.crowned else 0)
        return self.population_size * self.n_eval_episodes + self.champion_eval_episodes * contestants

    def generation_budget(self, total_timesteps: int) -> int:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The budget generations work to: ``total_timesteps``, less the steps kept for the final challenge
            until it is played (its :meth:`expected_final_challenge_cost`)
        """
        reserve = 0
        if self.final_challenge is None:
            reserve = self.expected_final_challenge_cost(total_timesteps) or 0
        return total_timesteps - reserve

    def _champion_budget_allows(self, n_contestants: int, rollout: PopulationRollout) -> bool:
        """
        :param n_contestants: Rows a challenge would play ``champion_eval_episodes`` held-out episodes for (a new
            champion's estimate included)
        :param rollout: The generation's evaluation (its mean episode length prices the challenge)
        :return: Whether the held-out steps so far plus this challenge's expected cost stay within ``champion_budget``
            of the environment steps so far (all of them: a GA's are all evaluation steps, XDDPG's explorers' count
            too), this generation's included, less the final challenge's share: its
            :meth:`expected_final_challenge_cost`, set aside in proportion to the budget spent, so that the held-out
            steps of a whole ``learn`` stay within ``champion_budget`` of its environment steps
        """
        cost = n_contestants * self.champion_eval_episodes * float(np.mean(rollout.lengths))
        steps = self.num_timesteps + rollout.n_steps + cost
        allowance = self.champion_budget * steps
        budget = self._total_timesteps
        if self.final_challenge is None and budget > 0:
            allowance -= (self.expected_final_challenge_cost(budget) or 0) * min(1.0, steps / budget)
        return self.held_out_timesteps + cost <= allowance

    def final_challenge_due(self, total_timesteps: int) -> bool:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: Whether the final challenge is to be played now: not played yet in this ``learn``, a challenger
            that fits (:meth:`final_challenge_size`), and the next step of the loop (a GA generation, an XDDPG
            rollout) would leave fewer steps than its cost
        """
        cost = self.expected_final_challenge_cost(total_timesteps) if self.final_challenge is None else None
        return cost is not None and cost > 0 and self.steps_left(total_timesteps) < cost + self._final_challenge_margin()

    def final_challenge_size(self, total_timesteps: int) -> int | None:
        """
        The final challenge is part of the champion rule, whose held-out episodes take at most ``champion_budget``
        of the budget: each challenger plays ``champion_eval_episodes`` episodes, the champion (if any) twice as many and a
        new champion as many again, priced at the longest episode seen; as many of :meth:`final_challengers` play,
        best first (XDDPG's agent first), as fit ``champion_budget * total_timesteps`` less the held-out steps
        already played (``held_out_timesteps``).

        :param total_timesteps: The budget ``learn`` works to
        :return: How many challengers the final challenge takes (0: none fits, or no held-out episodes); None
            before an episode length is known
        """
        length = self._episode_length_estimate()
        if self.champion_eval_episodes == 0:
            return 0
        if length is None:
            return None
        allowance = self.champion_budget * total_timesteps - self.held_out_timesteps
        fitting = int(allowance // (self.champion_eval_episodes * length)) - self._final_champion_plays()
        return max(0, min(self._n_final_challengers(), fitting))

    def expected_final_challenge_cost(self, total_timesteps: int) -> int | None:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The environment steps the final challenge may take: ``champion_eval_episodes`` for each of its
            :meth:`final_challenge_size` challengers, twice for the champion (if any) and once for a new champion, at the
            longest episode length seen (so that its episodes fit whole); 0 without challengers; None if unknown
        """
        size = self.final_challenge_size(total_timesteps)
        length = self._episode_length_estimate()
        if size is None or length is None:
            return None
        if size == 0:
            return 0
        return int(np.ceil((size + self._final_champion_plays()) * self.champion_eval_episodes * length))

    def _final_champion_plays(self) -> int:
        """:return: The rows of ``champion_eval_episodes`` episodes the final challenge plays beside its challengers:
        the champion's trial and estimate and a new champion's estimate, or only the latter without a champion"""
        return 3 if self.champion_state.crowned else 1

    def _n_final_challengers(self) -> int:
        """:return: The most rows :meth:`final_challengers` returns"""
        return self.n_champion_candidates

    def _episode_length_estimate(self) -> float | None:
        """:return: The longest episode a whole generation played (``longest_episode``, saved), None before one"""
        return float(self.longest_episode) if self.longest_episode > 0 else None

    def _final_challenge_margin(self) -> int:
        """The steps of one step of the training loop: GA's, a generation (its expected cost)."""
        return self.expected_generation_cost() or 0


def episode_limit(max_steps: int | None, n_episodes: int) -> int | None:
    """
    :param max_steps: Steps an evaluation may take at most (None: no limit)
    :param n_episodes: Episodes it plays
    :return: The ``max_episode_steps`` that keeps ``n_episodes`` episodes within ``max_steps`` (None: no limit)
    """
    return None if max_steps is None else max(1, max_steps // n_episodes)


def async_evaluation_steps(steps_left: int, expected_cost: int | None) -> int:
    """
    X-DDPG's asynchronous generations split the budget left at submission between the evaluation and the
    explorers stepping while it runs: the evaluation may take twice its expected cost (or half the budget left, if
    that is more), the explorers the rest, and once they have taken it they wait for the evaluation.

    :param steps_left: The steps the generation may take (:meth:`BudgetMixin.steps_left` of the generation budget)
    :param expected_cost: Its :meth:`BudgetMixin.expected_generation_cost` (None: unknown)
    :return: The steps its evaluation and held-out episodes may take
    """
    if expected_cost is None:
        return steps_left
    return min(steps_left, max(2 * expected_cost, steps_left // 2))


def episode_step_limit(env: VecEnv | None) -> int | None:
    """
    :param env: A model's training env
    :return: The ``TimeLimit`` of its first env's episodes (its spec's ``max_episode_steps``, or the
        ``_max_episode_steps`` of a ``TimeLimit`` wrapper made without a spec), None if it has none
    """
    if env is None:
        return None
    spec = env.get_attr("spec", [0])[0]
    limit = getattr(spec, "max_episode_steps", None)
    if limit is None:
        try:
            limit = env.get_attr("_max_episode_steps", [0])[0]
        except AttributeError:
            return None
    return int(limit) if isinstance(limit, int | np.integer) and limit > 0 else None


def all_callbacks(callback: BaseCallback | None) -> Iterator[BaseCallback]:
    """:return: ``callback`` and every callback inside it: a ``CallbackList``'s, an ``EventCallback``'s (an
    ``EveryNTimesteps``'s, an ``EvalCallback``'s ``callback_after_eval``) and an ``EvalCallback``'s
    ``callback_on_new_best``"""
    if callback is None:
        return
    yield callback
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from all_callbacks(child)
    if isinstance(callback, EventCallback):
        yield from all_callbacks(callback.callback)
    if isinstance(callback, EvalCallback):
        yield from all_callbacks(callback.callback_on_new_best)


def find_progress_bar(callback: BaseCallback) -> ProgressBarCallback | None:
    """:return: The ProgressBarCallback inside ``callback`` (a CallbackList tree), if any."""
    return next((c for c in all_callbacks(callback) if isinstance(c, ProgressBarCallback)), None)
