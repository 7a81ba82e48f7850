"""The duel of challengers and the champion on held-out episodes, the champion rule's one game."""

from collections.abc import Callable

import numpy as np
import torch as th

from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.evaluation import PopulationRollout
from sb3_xddpg.common.genetic import rank_fitness
from sb3_xddpg.common.results import Duel

#: Plays held-out episodes: ``(rows, max_steps, collect_transitions, n_episodes)`` to the rollout, or None when the
#: episodes cannot fit ``max_steps`` (not played); ``n_episodes`` None means ``champion_eval_episodes``.
HeldOutPlayer = Callable[[th.Tensor, int | None, bool, int | None], PopulationRollout | None]


def play_duel(
    champion: Champion,
    challengers: th.Tensor,
    play: HeldOutPlayer,
    *,
    n_episodes: int,
    generation: int,
    max_steps: int | None,
    collect_transitions: bool,
    allowance: int | None = None,
    episode_length: float | None = None,
) -> Duel:
    """
    The challengers and the champion play a held-out trial and its winner is confirmed (the guide's "The champion").

    :param champion: The champion, settled and crowned in place
    :param challengers: Flat parameters of the challengers, ``(n, n_params)``
    :param play: Plays the held-out episodes
    :param n_episodes: Trial episodes per row (``champion_eval_episodes``, or fewer when the share holds fewer)
    :param generation: The generation count a new champion is crowned in
    :param max_steps: Steps the held-out episodes may take (None: no limit)
    :param collect_transitions: Whether the held-out rollouts keep their transitions
    :param allowance: Held-out steps the whole duel may take for its longer trial (None: no longer trial)
    :param episode_length: The price of a held-out episode the budget knows (None: unknown)
    :return: What was played and decided
    """
    rows = champion.trial_rows(challengers)
    trial = play(rows, max_steps, collect_transitions, n_episodes)
    if trial is None or trial.n_cut:
        return Duel([] if trial is None else [trial])
    played = [trial]
    returns = np.asarray(trial.returns, dtype=np.float64)
    if allowance is not None:
        confirmation = n_episodes * max(int(np.max(trial.lengths)), int(episode_length or 0))
        rounds = _extra_trial_rounds(rows, trial, play, allowance, confirmation, max_steps, collect_transitions)
        played += rounds
        whole = [np.asarray(r.returns, dtype=np.float64) for r in rounds if not r.n_cut]
        returns = np.concatenate([returns, *whole], axis=1)
    means = returns.mean(axis=1)
    winner = champion.challenge(len(challengers), returns, means)
    trial_means = rank_fitness(th.as_tensor(means[: len(challengers)], dtype=th.float64)).numpy()
    champion_trial_mean = float(rank_fitness(champion.trial_returns.mean())) if champion.crowned else -np.inf
    crowned, unconfirmed, unconfirmed_returns = None, None, []
    if winner is not None:
        left = None if max_steps is None else max_steps - sum(r.n_steps for r in played)
        fresh = play(challengers[winner][None], left, collect_transitions, n_episodes)
        if fresh is not None:
            played.append(fresh)
        if _confirm(champion, challengers[winner], returns[winner], fresh, generation):
            crowned, champion_trial_mean = winner, float(trial_means[winner])
        elif fresh is not None:  # a fresh episode returned a non-finite value
            unconfirmed, unconfirmed_returns = winner, np.asarray(fresh.returns[0]).tolist()
    stds = returns[: len(challengers)].std(axis=1)
    return Duel(
        played, returns.shape[1], crowned, trial_means, champion_trial_mean, [], stds, unconfirmed, unconfirmed_returns
    )


def _confirm(
    champion: Champion, params: th.Tensor, trial_returns: np.ndarray, fresh: PopulationRollout | None, generation: int
) -> bool:
    """:return: Whether ``params`` was crowned: on ``fresh`` if finite, on its trial if they were cut (or None)"""
    if fresh is None or fresh.n_cut:
        champion.crown(params, th.as_tensor(trial_returns, dtype=th.float64), generation, held_out=False)
        return True
    if np.isfinite(fresh.returns[0]).all():
        champion.crown(params, th.as_tensor(fresh.returns[0], dtype=th.float64), generation, held_out=True)
        return True
    return False


def _extra_trial_rounds(
    rows: th.Tensor,
    trial: PopulationRollout,
    play: HeldOutPlayer,
    allowance: int,
    confirmation: int,
    max_steps: int | None,
    collect_transitions: bool,
) -> list[PopulationRollout]:
    """:return: Rounds of one more episode per row while they fit ``allowance`` less ``confirmation`` (the last may be cut)"""
    longest = int(np.max(trial.lengths))
    spent = trial.n_steps
    rounds: list[PopulationRollout] = []
    while True:
        room = allowance - confirmation - spent
        if max_steps is not None:
            room = min(room, max_steps - confirmation - spent)
        if room < len(rows) * longest:
            return rounds
        played = play(rows, room, collect_transitions, 1)
        assert played is not None  # room holds an episode per row
        spent += played.n_steps
        rounds.append(played)
        if played.n_cut:
            return rounds
        longest = max(longest, int(np.max(played.lengths)))
