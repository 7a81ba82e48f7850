"""The GA's operators, pure functions over a ``(population_size, n_params)`` tensor; randomness from a generator passed in."""

from collections.abc import Callable

import numpy as np
import torch as th


def rank_fitness(fitness: th.Tensor) -> th.Tensor:
    """:param fitness: Scalar fitness of each individual, shape ``(population_size,)``
    :return: A copy with every non-finite value ``-inf``, so that such an individual ranks below every finite one
    """
    return th.where(th.isfinite(fitness), fitness, th.full_like(fitness, -th.inf))


def fittest(fitness: np.ndarray | th.Tensor) -> tuple[int, float] | None:
    """:param fitness: Scalar fitness of each individual, shape ``(population_size,)``
    :return: The row and fitness of the fittest by :func:`rank_fitness` (the first of equals), None if none is finite
    """
    ranking = rank_fitness(th.as_tensor(fitness, dtype=th.float64))
    row = int(th.argmax(ranking))
    value = float(ranking[row])
    return (row, value) if np.isfinite(value) else None


def elite_indices(fitness: th.Tensor, n_elites: int) -> th.Tensor:
    """:param fitness: Ranking fitness (see :func:`rank_fitness`), shape ``(population_size,)``
    :param n_elites: How many indices to return
    :return: The ``n_elites`` fittest, fittest first (ties keep population order), shape ``(n_elites,)``
    """
    order = th.sort(fitness, descending=True, stable=True).indices
    return order[:n_elites]


def tournament_selection(fitness: th.Tensor, n_selected: int, tournament_size: int, rng: np.random.Generator) -> th.Tensor:
    """:param fitness: Ranking fitness (see :func:`rank_fitness`), shape ``(population_size,)``
    :param n_selected: Number of winners to return
    :param tournament_size: Contestants per tournament, between 1 and ``population_size``
    :param rng: Source of randomness
    :return: Each winner's index, the fittest of ``tournament_size`` drawn without replacement, shape ``(n_selected,)``
    """
    population_size = len(fitness)
    # One permutation prefix per tournament: contestants are distinct within a tournament.
    contestants = np.argsort(rng.random((n_selected, population_size)), axis=1)[:, :tournament_size]
    contestants_t = th.as_tensor(contestants, dtype=th.long)
    # Ties go to the contestant listed first, which is random.
    winners_pos = th.argmax(fitness[contestants_t], dim=1)
    return contestants_t[th.arange(n_selected), winners_pos]


def uniform_crossover(
    parents_a: th.Tensor,
    parents_b: th.Tensor,
    rng: np.random.Generator,
    block_ids: th.Tensor | None = None,
) -> th.Tensor:
    """:param parents_a: First parents, shape ``(n_children, n_params)``
    :param parents_b: Second parents, same shape
    :param rng: Source of randomness
    :param block_ids: Block of each gene, ``(n_params,)`` (a neuron's incoming weights and bias, ERL's row; None: a gene)
    :return: Children, each block from either parent with probability 1/2, shape ``(n_children, n_params)``
    """
    n_children, n_params = parents_a.shape
    if block_ids is None:
        take_b = th.as_tensor(rng.random((n_children, n_params)) < 0.5)
    else:
        n_blocks = int(block_ids.max()) + 1
        take_b = th.as_tensor(rng.random((n_children, n_blocks)) < 0.5)[:, block_ids]
    return th.where(take_b, parents_b, parents_a)


def gaussian_mutation(params: th.Tensor, sigma: float, rate: float, rng: np.random.Generator) -> th.Tensor:
    """:param params: Individuals to mutate, shape ``(n, n_params)``
    :param sigma: Standard deviation of the noise (>= 0)
    :param rate: Probability that a gene is mutated, in [0, 1]
    :param rng: Source of randomness
    :return: A copy, each gene given zero-mean Gaussian noise of std ``sigma`` with probability ``rate``
    """
    if sigma == 0.0 or rate == 0.0:
        return params.clone()
    shape = tuple(params.shape)
    noise = rng.standard_normal(shape, dtype=np.float32)
    mask = rng.random(shape, dtype=np.float32) < rate
    return params + th.as_tensor(noise * mask, dtype=params.dtype) * sigma


def screen_offspring(children: th.Tensor, scores: th.Tensor, n_keep: int) -> th.Tensor:
    """:param children: Candidate children, shape ``(n_children, n_params)``
    :param scores: Their surrogate fitness (PGPS's critic; a non-finite score ranks last), shape ``(n_children,)``
    :param n_keep: How many to keep, in ``[0, n_children]``
    :return: The rows kept, the highest scores, ascending: long tensor of shape ``(n_keep,)``
    """
    if scores.shape != (len(children),):
        raise ValueError(f"scores must have shape ({len(children)},), got {tuple(scores.shape)}")
    if not 0 <= n_keep <= len(children):
        raise ValueError(f"n_keep must be in [0, {len(children)}], got {n_keep}")
    ranked = th.sort(rank_fitness(scores.to("cpu", th.float64)), descending=True, stable=True).indices
    return th.sort(ranked[:n_keep]).values


def reproduce(
    population: th.Tensor,
    fitness: th.Tensor,
    *,
    n_elites: int,
    tournament_size: int,
    crossover_prob: float,
    mutation_sigma: float,
    mutation_rate: float,
    rng: np.random.Generator,
    block_ids: th.Tensor | None = None,
    n_candidates: int = 1,
    score: Callable[[th.Tensor], th.Tensor] | None = None,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    An elitist GA's generation: the elites, then tournament winners' offspring ordered by their first parent's fitness.

    :param population: Evaluated population, shape ``(population_size, n_params)``
    :param fitness: Ranking fitness (see :func:`rank_fitness`)
    :param n_elites: Number of elites, in ``[0, population_size)``
    :param tournament_size: Contestants per tournament
    :param crossover_prob: Probability that an offspring is a crossover of two parents
    :param mutation_sigma: See :func:`gaussian_mutation`
    :param mutation_rate: See :func:`gaussian_mutation`
    :param rng: Source of randomness
    :param block_ids: See :func:`uniform_crossover`
    :param n_candidates: Children made per offspring row (>= 1; 1: every child is kept)
    :param score: Maps children ``(n, n_params)`` to their surrogate fitness ``(n,)``; required with ``n_candidates`` above 1
    :return: ``(next_population, elites, parents)``: the elites' indices and each offspring's two parents', in row order
    """
    if n_candidates < 1 or (n_candidates > 1 and score is None):
        raise ValueError(f"n_candidates must be >= 1, and 1 without a score; got {n_candidates}")
    population_size = len(population)
    n_offspring = population_size - n_elites
    n_children = n_offspring * n_candidates
    elites = elite_indices(fitness, n_elites)
    parents_a = tournament_selection(fitness, n_children, tournament_size, rng)
    parents_b = tournament_selection(fitness, n_children, tournament_size, rng)
    order = th.sort(fitness[parents_a], descending=True, stable=True).indices
    parents_a, parents_b = parents_a[order], parents_b[order]

    children = uniform_crossover(population[parents_a], population[parents_b], rng, block_ids)
    crossed = th.as_tensor(rng.random(n_children) < crossover_prob)
    children = th.where(crossed[:, None], children, population[parents_a])
    children = gaussian_mutation(children, mutation_sigma, mutation_rate, rng)
    if n_candidates > 1:
        assert score is not None
        kept = screen_offspring(children, score(children), n_offspring)
        children, parents_a, parents_b = children[kept], parents_a[kept], parents_b[kept]
    next_population = th.cat([population[elites], children], dim=0)
    return next_population, elites, th.stack([parents_a, parents_b], dim=1)
