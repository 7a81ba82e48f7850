"""The step counts of GA and XDDPG and their budget rule (:class:`StepBudget`), its arithmetic as pure functions."""

from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_xddpg.common.champion import Champion, champion_plays
from sb3_xddpg.common.checks import GASettings
from sb3_xddpg.common.results import FinalChallenge, GenerationResult

#: Generations the champion may go unchallenged before a challenge may take what is left of the share of the whole
#: ``learn`` (:meth:`StepBudget.challenge_shape`), not only its pro-rata part of the steps so far.
MAX_UNCHALLENGED_GENERATIONS = 5


class StepBudget:
    """The evaluations' step counts and the budget rule, ``model.budget``, given the numbers it judges."""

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
        self.final_challenge: FinalChallenge | None = None
        self.step_limit: int | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.SAVED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__()  # type: ignore[misc]
        for name, value in state.items():
            setattr(self, name, value)

    def setup(self, settings: GASettings, champion: Champion, n_final_challengers: int, step_limit: int | None) -> None:
        """:param settings: The GA's settings
        :param champion: The search's champion (whether one is crowned changes what a challenge costs)
        :param n_final_challengers: The most challengers of the final challenge
        :param step_limit: The ``TimeLimit`` of the training env's episodes (:func:`episode_step_limit`), None if none
        """
        self.settings, self.champion = settings, champion
        self.n_final_challengers, self.step_limit = n_final_challengers, step_limit

    # Counting.

    def start_learn(self, reset_num_timesteps: bool, n_envs: int, envs_reset: bool) -> None:
        """:param reset_num_timesteps: Whether ``learn`` resets ``num_timesteps`` (the evaluations' counts follow it)
        :param n_envs: The explorers
        :param envs_reset: Whether SB3 resets the envs (new explorer episodes begin)
        :raises ValueError: if the episodes go on but the model holds no step count of ``n_envs`` open episodes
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

    def count(self, n_population: int, n_held_out: int) -> int:
        """:param n_population: Steps of the population's evaluation
        :param n_held_out: Steps of held-out episodes
        :return: The environment steps to count in ``num_timesteps``
        """
        self.eval_timesteps += n_population + n_held_out
        self.held_out_timesteps += n_held_out
        return n_population + n_held_out

    def count_generation(self, result: GenerationResult) -> int:
        """:param result: A generation (its steps are the next one's expected cost; a cut one and horizon cuts set no price)
        :return: The environment steps to count
        """
        rollout = result.rollout
        n_population = rollout.n_steps
        steps = self.count(n_population, result.n_steps - n_population)
        self.last_generation_timesteps = steps
        whole = rollout.lengths if rollout.horizon_cut is None else rollout.lengths[~rollout.horizon_cut]
        if not result.cut_by_budget and whole.size:
            self.longest_episode = max(self.longest_episode, int(np.max(whole)))
        return steps

    def count_final_challenge(self, result: FinalChallenge) -> int:
        """:param result: This ``learn``'s final challenge, kept as ``final_challenge``
        :return: The environment steps to count
        """
        self.final_challenge = result
        return self.count(0, result.n_steps)

    def count_explorer_episodes(self, dones: np.ndarray) -> None:
        """:param dones: Which explorers' episodes the VecEnv step ended (their lengths join ``explorer_episode_lengths``)"""
        self.explorer_episode_steps += 1
        for i in np.flatnonzero(dones):
            self.explorer_episode_lengths.append(int(self.explorer_episode_steps[i]))
            self.explorer_episode_steps[i] = 0

    # The rule.

    def steps_left(self, total_timesteps: int, num_timesteps: int) -> int:
        """:param total_timesteps: The budget ``learn`` works to
        :param num_timesteps: The steps so far
        :return: The steps left
        """
        return total_timesteps - num_timesteps

    def generation_can_start(self, total_timesteps: int, num_timesteps: int) -> bool:
        """:param total_timesteps: The budget ``learn`` works to
        :param num_timesteps: The steps so far
        :return: Whether the steps left hold a step for each evaluation episode of a generation
        """
        return self.steps_left(total_timesteps, num_timesteps) >= self.settings.population_size * self.settings.n_eval_episodes

    def generation_fits_budget(self, total_timesteps: int, num_timesteps: int) -> bool:
        """:param total_timesteps: The budget ``learn`` works to
        :param num_timesteps: The steps so far
        :return: Whether an XDDPG generation may start: it can, and its known :meth:`expected_generation_cost` fits
        """
        cost = self.expected_generation_cost()
        fits = cost is not None and cost <= self.steps_left(total_timesteps, num_timesteps)
        return fits and self.generation_can_start(total_timesteps, num_timesteps)

    def expected_generation_cost(self) -> int | None:
        """:return: The next generation's expected steps: the last one's, else its episodes at the explorers' mean length"""
        if self.last_generation_timesteps > 0:
            return self.last_generation_timesteps
        lengths = self.explorer_episode_lengths
        length = float(np.mean(lengths)) if lengths else self.step_limit
        return first_generation_cost(length, self.episodes_per_generation)

    def first_generation_hint(self, interval: int | None, wait: int = 0) -> str:
        """
        :param interval: The explorer steps between generations (None: a GA's, which has none)
        :param wait: The explorer steps before the first interval counts (``learning_starts`` under a share)
        :return: What budget a first generation needs, as the end of a sentence
        """
        cost = self.expected_generation_cost()
        if interval is None:
            if cost is None:
                return ": the cost of a generation is unknown (the env's episodes have no TimeLimit)"
            return f": a generation with its held-out episodes costs about {cost} env steps"
        every = f"generations come every {interval} explorer steps" + (f", the first after {wait} more" if wait else "")
        if cost is None:
            return f": {every}, and none starts while its cost is unknown (the env's episodes have no TimeLimit)"
        needed = wait + interval + cost
        return f": {every} and one costs about {cost} env steps, so a budget of about {needed} would hold one"

    @property
    def episodes_per_generation(self) -> int:
        """The most episodes the next generation plays (:func:`episodes_per_generation`)."""
        return episodes_per_generation(self.settings, self.champion.crowned)

    def generation_budget(self, total_timesteps: int) -> int:
        """:param total_timesteps: The budget ``learn`` works to
        :return: The budget generations work to: less the final challenge's reserve until it is played
        """
        return total_timesteps - self.final_challenge_reserve(total_timesteps)

    def challenge_shape(
        self, n_candidates: int, price: float, generation_steps: int, overdue: bool, num_timesteps: int, total_timesteps: int
    ) -> tuple[int, int] | None:
        """:param n_candidates: The challengers a generation's challenge may take, strongest first
        :param price: The expected steps of one of its held-out episodes
        :param generation_steps: The steps of the generation's evaluation, not counted yet
        :param overdue: Whether the title went unchallenged for :data:`MAX_UNCHALLENGED_GENERATIONS`
        :param num_timesteps: The steps so far
        :param total_timesteps: The budget of ``learn`` (0: unknown)
        :return: The first of :func:`challenge_shapes` that fits the share (:func:`challenge_fits`), None if none fits
        """
        budget = total_timesteps
        reserve = self.final_challenge_reserve(budget) if budget > 0 else 0
        steps = num_timesteps + generation_steps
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

    def final_challenge_due(self, total_timesteps: int, num_timesteps: int, margin: int) -> bool:
        """:param total_timesteps: The budget ``learn`` works to
        :param num_timesteps: The steps so far
        :param margin: The steps of the next step of the training loop (a GA generation, an XDDPG rollout)
        :return: Whether the final challenge, unplayed and of known cost, is due: the next loop step would leave less
        """
        cost = None if self.final_challenge is not None else self.expected_final_challenge_cost(total_timesteps)
        return cost is not None and cost > 0 and self.steps_left(total_timesteps, num_timesteps) < cost + margin

    def final_challenge_shape(self, total_timesteps: int, steps_left: int | None = None) -> tuple[int, int] | None:
        """:param total_timesteps: The budget ``learn`` works to
        :param steps_left: The steps the final challenge may take at most (None: no bound but the share)
        :return: Its challengers and held-out episodes each (:func:`final_challenge_shape`); None while no price is known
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
        """:param total_timesteps: The budget ``learn`` works to
        :return: The steps the final challenge may take (0 without challengers, None if unknown)
        """
        shape = self.final_challenge_shape(total_timesteps)
        if shape is None:
            return None
        challengers, episodes = shape
        if challengers == 0:
            return 0
        price = self.episode_length_estimate() or 0.0
        return int(np.ceil((challengers + champion_plays(self.champion.crowned)) * episodes * price))

    def final_challenge_reserve(self, total_timesteps: int) -> int:
        """:param total_timesteps: The budget ``learn`` works to
        :return: The steps kept for the final challenge until it is played: its smallest shape's cost if the share holds it
        """
        shape = None if self.final_challenge is not None else self.final_challenge_shape(total_timesteps)
        if shape is None or shape == (0, 0):
            return 0
        return int(np.ceil((1 + champion_plays(True)) * (self.episode_length_estimate() or 0.0)))

    def episode_length_estimate(self) -> float | None:
        """:return: A held-out episode's price: the ``TimeLimit``, else the longest whole episode seen; None before any"""
        if self.step_limit is not None:
            return float(self.step_limit)
        if self.longest_episode > 0:
            return float(self.longest_episode)
        if self.explorer_episode_lengths:
            return float(np.max(self.explorer_episode_lengths))
        return None


def first_generation_cost(episode_length: float | None, n_episodes: int) -> int | None:
    """:param episode_length: The expected length of an episode (None: unknown)
    :param n_episodes: The episodes a generation plays at most
    :return: The steps of ``n_episodes`` such episodes, rounded up; None when the length is unknown
    """
    if episode_length is None:
        return None
    return int(np.ceil(episode_length * n_episodes))


def episodes_per_generation(settings: GASettings, crowned: bool) -> int:
    """:param settings: The GA's settings
    :param crowned: Whether a champion is crowned
    :return: The most episodes a generation plays, its challenge's (:func:`champion_plays`) included
    """
    contestants = settings.n_champion_candidates + champion_plays(crowned)
    return settings.population_size * settings.n_eval_episodes + settings.champion_eval_episodes * contestants


def challenge_fits(
    cost: float, *, steps: float, held_out: int, champion_budget: float, total: int, final_reserve: int
) -> bool:
    """:param cost: The expected held-out steps of a challenge
    :param steps: The environment steps so far, the generation's evaluation included
    :param held_out: The held-out steps so far
    :param champion_budget: The share of environment steps held-out episodes may take
    :param total: The budget of ``learn`` (0: unknown)
    :param final_reserve: The final challenge's expected cost (0: played, or none)
    :return: Whether held-out steps plus ``cost`` stay within ``champion_budget`` of all steps, less the prorated reserve
    """
    steps = steps + cost
    allowance = champion_budget * steps
    if total > 0:
        allowance -= final_reserve * min(1.0, steps / total)
    return held_out + cost <= allowance


def final_challenge_shape(
    settings: GASettings,
    total_timesteps: int,
    held_out_timesteps: int,
    episode_length: float | None,
    crowned: bool,
    n_final_challengers: int,
    steps_left: int | None = None,
) -> tuple[int, int] | None:
    """:param settings: The GA's settings
    :param total_timesteps: The budget of ``learn``
    :param held_out_timesteps: The held-out steps already played
    :param episode_length: The price of a held-out episode (None: unknown)
    :param crowned: Whether a champion is crowned
    :param n_final_challengers: The most challengers
    :param steps_left: The steps the final challenge may take at most (None: no bound but the share)
    :return: The first of :func:`challenge_shapes` that fits the share left and ``steps_left`` (else ``(0, 0)``), or None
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
    """:param n_challengers: The challengers, strongest first
    :param n_episodes: ``champion_eval_episodes``
    :return: The (challengers, episodes per row), largest first: fewer challengers, then the strongest at fewer episodes
    """
    for challengers in range(n_challengers, 0, -1):
        yield challengers, n_episodes
    if n_challengers > 0:
        for episodes in range(n_episodes - 1, 0, -1):
            yield 1, episodes


def episode_limit(max_steps: int | None, n_episodes: int) -> int | None:
    """:param max_steps: Steps an evaluation may take at most (None: no limit)
    :param n_episodes: Episodes it plays
    :return: The ``max_episode_steps`` that keeps ``n_episodes`` episodes within ``max_steps`` (None: no limit)
    """
    return None if max_steps is None else max(1, max_steps // n_episodes)


def async_evaluation_steps(steps_left: int, expected_cost: int | None) -> int:
    """:param steps_left: The steps an asynchronous generation may take (:meth:`StepBudget.steps_left`)
    :param expected_cost: Its :meth:`StepBudget.expected_generation_cost` (None: unknown)
    :return: The steps its evaluation may take: twice its cost, or half the steps left if more (the explorers the rest)
    """
    if expected_cost is None:
        return steps_left
    return min(steps_left, max(2 * expected_cost, steps_left // 2))


def episode_step_limit(env: VecEnv | None) -> int | None:
    """:param env: A model's training env
    :return: Its first env's ``TimeLimit`` (the spec's ``max_episode_steps``, or a wrapper's), None if it has none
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
