"""When X-DDPG's generations come: the interval and the population's share of env steps, following who wins."""

from sb3_xddpg.xtd3.pending import next_generation_interval


def next_ga_share(share: float, bounds: tuple[float, float], learner_won: bool) -> float:
    """:return: ``share`` halved after the learner won, doubled after it lost, within ``bounds``"""
    low, high = bounds
    return min(high, max(low, share / 2 if learner_won else share * 2))


def interval_for_share(share: float, generation_cost: int) -> int:
    """:return: The explorer steps between generations that give the population ``share`` of the env steps (>= 1)"""
    return max(1, round(generation_cost * (1 - share) / share))


def next_allocation(
    interval: int,
    share: float | None,
    learner_won: bool,
    freq_bounds: tuple[int, int] | None,
    share_bounds: tuple[float, float] | None,
    generation_cost: int,
) -> tuple[int, float | None]:
    """
    :param interval: The explorer steps between the last two generations
    :param share: The population's share of env steps now (None: without ``ga_share_bounds``)
    :param learner_won: Whether the injected actor ranked among the ``max(1, n_elites)`` fittest
    :param freq_bounds: ``generation_freq_bounds``
    :param share_bounds: ``ga_share_bounds``
    :param generation_cost: The env steps of the last generation
    :return: The next interval and share (as they were without either bounds)
    """
    if freq_bounds is not None:
        return next_generation_interval(interval, freq_bounds, learner_won), share
    if share_bounds is not None and share is not None:
        share = next_ga_share(share, (share_bounds[0], share_bounds[1]), learner_won)
        return interval_for_share(share, generation_cost), share
    return interval, share
