"""
Counting environment steps, and the budget rule of GA and XDDPG, in one object: :class:`StepBudget` decides what
``num_timesteps``, ``explorer_timesteps`` and the progress bar show, and when a generation, a challenge of the
champion or the final challenge may take steps. The rule's arithmetic is in the pure functions below it.

- **Counting.** ``num_timesteps`` counts every environment step: SB3 counts the explorers' (XDDPG), and
  :meth:`StepBudget.count` the evaluations' (the population's and the held-out episodes'), the one place that
  does. ``eval_timesteps`` and ``held_out_timesteps`` hold the evaluations' part, ``explorer_timesteps`` is the
  rest, and the progress bar of ``learn(progress_bar=True)`` shows every step of the ``learn`` call.
- **The rule.** :meth:`StepBudget.generation_can_start` and :meth:`StepBudget.generation_fits_budget`
  (generations), :meth:`StepBudget.challenge_shape` (the champion's share, ``champion_budget``),
  :meth:`StepBudget.generation_budget` and :meth:`StepBudget.final_challenge_due` (the final challenge's
  reserve), :func:`async_evaluation_steps` (X-DDPG's asynchronous split).
"""

from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback, EventCallback, ProgressBarCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GASettings
from sb3_xddpg.common.results import FinalChallenge

#: Generations the champion may go unchallenged before a challenge may take what is left of the share of the whole
#: ``learn`` (:meth:`StepBudget.challenge_shape`), not only its pro-rata part of the steps so far.
MAX_UNCHALLENGED_GENERATIONS = 5


class StepBudget:
    """
    The step counts of a GA or an X-DDPG and the budget rule, ``model.budget``. It is given the GA's settings, the
    champion (whether one is crowned changes what a challenge costs) and the algorithm whose ``num_timesteps`` it
    counts into (:meth:`setup`).

    Saved with the model (SB3's ``save`` pickles it; :meth:`__getstate__`): ``eval_timesteps`` and
    ``held_out_timesteps`` (reset with ``num_timesteps``), ``last_generation_timesteps`` (the steps the last
    generation took, the next one's expected cost), ``longest_episode`` (the longest episode a whole generation
    played, the price of a held-out episode in the final challenge), ``explorer_episode_lengths`` (the last 100
    explorer episodes') and ``explorer_episode_steps`` (the steps of each explorer's open episode). Not saved:
    ``final_challenge``, the final challenge of this ``learn`` (None until it is played), whose steps the budget
    keeps aside until then.
    """

    SAVED = (
        "eval_timesteps",
        "held_out_timesteps",
        "last_generation_timesteps",
        "longest_episode",
        "explorer_episode_lengths",
        "explorer_episode_steps",
    )

    def __init__(self) -> None:
        self.eval_timesteps = 0
        self.held_out_timesteps = 0
        self.last_generation_timesteps = 0
        self.longest_episode = 0
        self.explorer_episode_lengths: deque[int] = deque(maxlen=100)
        self.explorer_episode_steps = np.zeros(0, dtype=np.int64)
        self._clear_learn_state()

    def _clear_learn_state(self) -> None:
        """What one ``learn`` call holds: not saved."""
        self.final_challenge: FinalChallenge | None = None
        self._progress_bar: ProgressBarCallback | None = None
        self._callbacks: list[BaseCallback] = []

    def __getstate__(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.SAVED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__()  # type: ignore[misc]
        for name, value in state.items():
            setattr(self, name, value)

    def setup(self, settings: GASettings, champion: Champion, model: BaseAlgorithm, n_final_challengers: int) -> None:
        """
        :param settings: The GA's settings
        :param champion: The search's champion
        :param model: The algorithm whose ``num_timesteps``, ``_total_timesteps`` and env it reads
        :param n_final_challengers: The most challengers the final challenge takes (GA: ``n_champion_candidates``,
            XDDPG: one more, the learner's actor)
        """
        self.settings, self.champion, self.model = settings, champion, model
        self.n_final_challengers = n_final_challengers

    # Counting.

    def start_learn(self, callback: BaseCallback, reset_num_timesteps: bool, n_envs: int, envs_reset: bool) -> None:
        """
        The start of ``learn``: with ``reset_num_timesteps``, the evaluations' counts start again with
        ``num_timesteps``; the final challenge's steps are kept until it is played.

        :param callback: The callbacks of this ``learn`` (whose ``num_timesteps`` :meth:`count` keeps up to date)
        :param reset_num_timesteps: Whether ``learn`` resets ``num_timesteps``
        :param n_envs: The explorers
        :param envs_reset: Whether SB3 resets the envs (new explorer episodes begin)
        :raises ValueError: if the episodes go on but the model holds no step count of ``n_envs`` open episodes (a
            model saved before they were kept, loaded with ``force_reset=False``)
        """
        if reset_num_timesteps:
            self.eval_timesteps = 0
            self.held_out_timesteps = 0
        self.final_challenge = None
        if envs_reset:
            self.explorer_episode_steps = np.zeros(n_envs, dtype=np.int64)
        elif len(self.explorer_episode_steps) != n_envs:
            raise ValueError(
                f"the model holds the step counts of {len(self.explorer_episode_steps)} open explorer episodes, its env "
                f"has {n_envs} explorers: load it with force_reset=True (SB3's default) to begin new episodes"
            )
        self._progress_bar = find_progress_bar(callback)
        self._callbacks = list(all_callbacks(callback))

    def count(self, n_population: int, n_held_out: int) -> None:
        """
        Count evaluation steps, the one place that does: every one is an environment step of ``num_timesteps``,
        which the progress bar and the ``num_timesteps`` of every callback of ``learn`` follow at once (SB3 sets a
        callback's at each ``on_step``, and evaluation steps come between two, or after the last).

        :param n_population: Steps of the population's evaluation (scalar fitness)
        :param n_held_out: Steps of held-out episodes (the champion rule)
        """
        self.eval_timesteps += n_population + n_held_out
        self.held_out_timesteps += n_held_out
        self.model.num_timesteps += n_population + n_held_out
        self.show_progress()
        for callback in self._callbacks:
            callback.num_timesteps = self.model.num_timesteps

    def count_generation(self, n_population: int, n_held_out: int, longest: int | None) -> None:
        """
        Count a generation's steps (:meth:`count`), which the next generation is expected to cost.

        :param n_population: Steps of its evaluation
        :param n_held_out: Steps of its held-out episodes
        :param longest: Its longest episode, None if the budget cut it (a cut episode sets no price)
        """
        self.count(n_population, n_held_out)
        self.last_generation_timesteps = n_population + n_held_out
        if longest is not None:
            self.longest_episode = max(self.longest_episode, longest)

    def count_explorer_episodes(self, dones: np.ndarray) -> None:
        """
        :param dones: Which explorers' episodes the VecEnv step ended (SB3's ``_update_info_buffer`` passes them at
            every explorer step); their lengths join ``explorer_episode_lengths``
        """
        self.explorer_episode_steps += 1
        for i in np.flatnonzero(dones):
            self.explorer_episode_lengths.append(int(self.explorer_episode_steps[i]))
            self.explorer_episode_steps[i] = 0

    @property
    def explorer_timesteps(self) -> int:
        """Environment steps of the explorers: ``num_timesteps`` but the evaluations' ``eval_timesteps`` (0 for a GA)."""
        return self.model.num_timesteps - self.eval_timesteps

    def show_progress(self) -> None:
        """
        Show every environment step of this ``learn`` on its progress bar. SB3's ``ProgressBarCallback`` adds
        ``n_envs`` at each ``on_step`` (an explorer step of XDDPG, but a whole generation of GA): this sets the bar to
        ``num_timesteps`` less its value when ``learn`` started, whatever it added.
        """
        bar = self._progress_bar
        if bar is not None:
            bar.pbar.update(self.model.num_timesteps - self.model._num_timesteps_at_start - bar.pbar.n)

    # The rule.

    def steps_left(self, total_timesteps: int) -> int:
        """:return: Environment steps left in ``learn``'s budget (``total_timesteps``, SB3's ``_total_timesteps``)"""
        return total_timesteps - self.model.num_timesteps

    def generation_can_start(self, total_timesteps: int) -> bool:
        """
        The budget rule of GA and XDDPG, in three parts. (1) A generation may start only while the budget left holds
        a step for each of its evaluation episodes. (2) Every generation, the first included, takes at most the
        steps left: its episodes are truncated to fit, so ``num_timesteps`` never passes ``total_timesteps``, and a
        generation truncated that way changes neither the population nor the champion (a cut episode is no finished
        episode for fitness). So the GA evolves until the budget is spent, its last generation truncated, and ends
        within one step per evaluation episode of ``total_timesteps``. (3) XDDPG's explorers use the steps a
        truncated generation would waste: its generations also need :meth:`generation_fits_budget`.

        :param total_timesteps: The budget ``learn`` works to
        :return: Whether a generation may start now
        """
        return self.steps_left(total_timesteps) >= self.settings.population_size * self.settings.n_eval_episodes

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
            (``last_generation_timesteps``); before a model's first generation, :attr:`episodes_per_generation` times
            the mean length of the explorers' finished episodes (``explorer_episode_lengths``), or before any has
            finished the env's ``TimeLimit`` (:func:`episode_step_limit`); None when none of these is known
        """
        if self.last_generation_timesteps > 0:
            return self.last_generation_timesteps
        lengths = self.explorer_episode_lengths
        length = float(np.mean(lengths)) if lengths else episode_step_limit(self.model.env)
        return first_generation_cost(length, self.episodes_per_generation)

    @property
    def episodes_per_generation(self) -> int:
        """The most episodes the next generation plays (:func:`episodes_per_generation`)."""
        return episodes_per_generation(self.settings, self.champion.crowned)

    def generation_budget(self, total_timesteps: int) -> int:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The budget generations work to: ``total_timesteps``, less the steps kept for the final challenge
            until it is played (its :meth:`expected_final_challenge_cost`)
        """
        return total_timesteps - self.final_challenge_reserve(total_timesteps)

    def challenge_shape(self, n_candidates: int, price: float, generation_steps: int, overdue: bool) -> tuple[int, int] | None:
        """
        :param n_candidates: The challengers a generation's challenge may take, strongest first
        :param price: The expected steps of one of its held-out episodes
        :param generation_steps: The steps of the generation's evaluation, not counted yet
        :param overdue: Whether the title has gone unchallenged for :data:`MAX_UNCHALLENGED_GENERATIONS`: the
            challenge may then take what is left of ``champion_budget`` of the whole ``learn``, not only of the steps
            so far
        :return: The first of :func:`challenge_shapes` (challengers, held-out episodes each) that fits the champion's
            share (:func:`challenge_fits`), with the final challenge's reserve set aside; None if none fits
        """
        budget = self.model._total_timesteps
        reserve = self.final_challenge_reserve(budget) if budget > 0 else 0
        steps = self.model.num_timesteps + generation_steps
        for challengers, episodes in challenge_shapes(n_candidates, self.settings.champion_eval_episodes):
            cost = (challengers + champion_plays(True)) * episodes * price
            fits = challenge_fits(
                cost,
                steps=steps,
                held_out=self.held_out_timesteps,
                champion_budget=self.settings.champion_budget,
                total=budget,
                final_reserve=reserve,
            )
            if overdue and budget > 0:
                fits = self.held_out_timesteps + cost <= self.settings.champion_budget * budget - reserve
            if fits:
                return challengers, episodes
        return None

    def final_challenge_due(self, total_timesteps: int, margin: int) -> bool:
        """
        :param total_timesteps: The budget ``learn`` works to
        :param margin: The steps of the next step of the training loop (a GA generation, an XDDPG rollout)
        :return: Whether the final challenge is to be played now: not played yet in this ``learn``, a challenger
            that fits (:meth:`final_challenge_shape`), and the next step of the loop would leave fewer steps than
            its cost
        """
        cost = None if self.final_challenge is not None else self.expected_final_challenge_cost(total_timesteps)
        return cost is not None and cost > 0 and self.steps_left(total_timesteps) < cost + margin

    def final_challenge_shape(self, total_timesteps: int, steps_left: int | None = None) -> tuple[int, int] | None:
        """
        :param total_timesteps: The budget ``learn`` works to
        :param steps_left: The steps the final challenge may take at most (None: no bound but the share)
        :return: The final challenge's challengers and held-out episodes each (:func:`final_challenge_shape`), each
            episode priced at :meth:`episode_length_estimate`; None before an episode length is known
        """
        return final_challenge_shape(
            self.settings,
            total_timesteps,
            self.held_out_timesteps,
            self.episode_length_estimate(),
            self.champion.crowned,
            self.n_final_challengers,
            steps_left,
        )

    def expected_final_challenge_cost(self, total_timesteps: int) -> int | None:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The environment steps the final challenge may take: its :meth:`final_challenge_shape`'s episodes, its
            challengers' and :func:`champion_plays` rows', at :meth:`episode_length_estimate`; 0 without challengers;
            None if unknown
        """
        shape = self.final_challenge_shape(total_timesteps)
        if shape is None:
            return None
        return self._final_challenge_cost(*shape)

    def final_challenge_reserve(self, total_timesteps: int) -> int:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The steps kept for the final challenge until it is played in this ``learn``: the cost of its smallest
            shape, one challenger and one held-out episode per row (the learner's actor first, against a champion),
            if the champion's share holds it; 0 once played, while the price of an episode is unknown, or when the
            share holds none
        """
        shape = None if self.final_challenge is not None else self.final_challenge_shape(total_timesteps)
        if shape is None or shape == (0, 0):
            return 0
        return int(np.ceil((1 + champion_plays(True)) * (self.episode_length_estimate() or 0.0)))

    def _final_challenge_cost(self, challengers: int, episodes: int) -> int:
        """:return: The steps of a final challenge of ``challengers`` playing ``episodes`` each, beside the champion's
        rows (:func:`champion_plays`), at :meth:`episode_length_estimate`"""
        if challengers == 0:
            return 0
        price = self.episode_length_estimate() or 0.0
        return int(np.ceil((challengers + champion_plays(self.champion.crowned)) * episodes * price))

    def episode_length_estimate(self) -> float | None:
        """
        :return: The price of a held-out episode: the env's ``TimeLimit`` when it has one (:func:`episode_step_limit`,
            so that a whole episode always fits), else the longest episode a whole generation played
            (``longest_episode``), else the longest of the explorers' recent episodes; None before any of these
        """
        limit = episode_step_limit(self.model.env)
        if limit is not None:
            return float(limit)
        if self.longest_episode > 0:
            return float(self.longest_episode)
        if self.explorer_episode_lengths:
            return float(np.max(self.explorer_episode_lengths))
        return None


def first_generation_cost(episode_length: float | None, n_episodes: int) -> int | None:
    """
    :param episode_length: The expected length of an episode (None: unknown)
    :param n_episodes: The episodes a generation plays at most
    :return: The steps a model's first generation is expected to take, ``n_episodes`` episodes of
        ``episode_length`` rounded up; None when the length is unknown
    """
    if episode_length is None:
        return None
    return int(np.ceil(episode_length * n_episodes))


def episodes_per_generation(settings: GASettings, crowned: bool) -> int:
    """
    :param settings: The GA's settings
    :param crowned: Whether a champion is crowned
    :return: The most episodes a generation plays: ``n_eval_episodes`` per individual, then ``champion_eval_episodes``
        for each challenger and :func:`champion_plays` more
    """
    contestants = settings.n_champion_candidates + champion_plays(crowned)
    return settings.population_size * settings.n_eval_episodes + settings.champion_eval_episodes * contestants


def challenge_fits(
    cost: float, *, steps: float, held_out: int, champion_budget: float, total: int, final_reserve: int
) -> bool:
    """
    :param cost: The expected held-out steps of a challenge
    :param steps: The environment steps so far, the generation's evaluation included
    :param held_out: The held-out steps so far
    :param champion_budget: The share of environment steps held-out episodes may take
    :param total: The budget of ``learn`` (0: unknown)
    :param final_reserve: The final challenge's expected cost (0: played, or none)
    :return: Whether the held-out steps so far plus ``cost`` stay within ``champion_budget`` of the environment steps
        so far plus ``cost`` (all of them: a GA's are all evaluation steps, XDDPG's explorers' count too), less the
        final challenge's reserve set aside in proportion to the budget spent, so that the held-out steps of a whole
        ``learn`` stay within ``champion_budget`` of its environment steps
    """
    steps = steps + cost
    allowance = champion_budget * steps
    if total > 0:
        allowance -= final_reserve * min(1.0, steps / total)
    return held_out + cost <= allowance


def champion_plays(crowned: bool) -> int:
    """
    :return: The rows of ``champion_eval_episodes`` held-out episodes a challenge plays beside its challengers:
        the champion's trial and estimate and a new champion's estimate, or only the latter without a champion (the one
        place this rule is written)
    """
    return 3 if crowned else 1


def final_challenge_shape(
    settings: GASettings,
    total_timesteps: int,
    held_out_timesteps: int,
    episode_length: float | None,
    crowned: bool,
    n_final_challengers: int,
    steps_left: int | None = None,
) -> tuple[int, int] | None:
    """
    :param settings: The GA's settings
    :param total_timesteps: The budget of ``learn``
    :param held_out_timesteps: The held-out steps already played
    :param episode_length: The price of a held-out episode (None: unknown)
    :param crowned: Whether a champion is crowned
    :param n_final_challengers: The most challengers
    :param steps_left: The steps the final challenge may take at most (None: no bound but the share)
    :return: The first of :func:`challenge_shapes` (challengers, held-out episodes per row) whose rows, the
        champion's included (:func:`champion_plays`), fit ``champion_budget * total_timesteps`` less
        ``held_out_timesteps`` and ``steps_left``; ``(0, 0)`` when none fits or without held-out episodes; None when
        ``episode_length`` is unknown
    """
    if settings.champion_eval_episodes == 0:
        return 0, 0
    if episode_length is None:
        return None
    room = settings.champion_budget * total_timesteps - held_out_timesteps
    if steps_left is not None:
        room = min(room, steps_left)
    plays = champion_plays(crowned)
    shapes = challenge_shapes(n_final_challengers, settings.champion_eval_episodes)
    return next(((c, n) for c, n in shapes if (c + plays) * n * episode_length <= room), (0, 0))


def challenge_shapes(n_challengers: int, n_episodes: int) -> Iterator[tuple[int, int]]:
    """
    The shapes a challenge of the champion may take, largest first: every challenger at ``n_episodes`` held-out
    episodes each, then fewer challengers (the strongest kept), then the strongest alone at fewer episodes, down to
    one (the one place this order is written).

    :param n_challengers: The challengers, strongest first
    :param n_episodes: ``champion_eval_episodes``
    :return: (challengers, episodes per row) pairs
    """
    for challengers in range(n_challengers, 0, -1):
        yield challengers, n_episodes
    if n_challengers > 0:
        for episodes in range(n_episodes - 1, 0, -1):
            yield 1, episodes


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

    :param steps_left: The steps the generation may take (:meth:`StepBudget.steps_left` of the generation budget)
    :param expected_cost: Its :meth:`StepBudget.expected_generation_cost` (None: unknown)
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
    """
    :return: ``callback`` and every callback inside it: a ``CallbackList``'s, an ``EventCallback``'s (an
        ``EveryNTimesteps``'s, an ``EvalCallback``'s ``callback_after_eval``) and an ``EvalCallback``'s
        ``callback_on_new_best``
    """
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
