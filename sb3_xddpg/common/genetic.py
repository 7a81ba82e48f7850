"""
Genetic operators as small pure functions.

Every operator works on a population stored as a ``(population_size, n_params)`` float tensor and a fitness
vector of shape ``(population_size,)``, in the manner of DEAP and EvoTorch. Randomness always comes from an
explicit :class:`numpy.random.Generator`, so that a run is reproducible and the generator can be saved with
the model.
"""

from collections.abc import Callable

import numpy as np
import torch as th


def rank_fitness(fitness: th.Tensor) -> th.Tensor:
    """
    Fitness used for ranking: NaN and infinite values become ``-inf``.

    A non-finite mean return means the evaluation went wrong (a diverging policy or environment), so such an
    individual ranks below every individual with a finite fitness: it is never preferred by selection, never an
    elite unless the population has fewer finite individuals than elites, and never the champion.

    :param fitness: Scalar fitness of each individual, shape ``(population_size,)``
    :return: A copy of ``fitness`` with every non-finite value replaced by ``-inf``
    """
    return th.where(th.isfinite(fitness), fitness, th.full_like(fitness, -th.inf))


def fittest(fitness: np.ndarray | th.Tensor) -> tuple[int, float] | None:
    """
    :param fitness: Scalar fitness of each individual, shape ``(population_size,)``
    :return: The row and fitness of the fittest individual by :func:`rank_fitness` (the first of equals), None if
        no fitness is finite
    """
    ranking = rank_fitness(th.as_tensor(fitness, dtype=th.float64))
    row = int(th.argmax(ranking))
    value = float(ranking[row])
    return (row, value) if np.isfinite(value) else None


def elite_indices(fitness: th.Tensor, n_elites: int) -> th.Tensor:
    """
    Indices of the ``n_elites`` fittest individuals, fittest first (ties keep population order).

    :param fitness: Ranking fitness (see :func:`rank_fitness`), shape ``(population_size,)``
    :param n_elites: How many indices to return
    :return: Long tensor of shape ``(n_elites,)``
    """
    order = th.sort(fitness, descending=True, stable=True).indices
    return order[:n_elites]


def tournament_selection(fitness: th.Tensor, n_selected: int, tournament_size: int, rng: np.random.Generator) -> th.Tensor:
    """
    Tournament selection: each winner is the fittest of ``tournament_size`` individuals drawn without replacement.

    The probability of being selected increases with fitness; the weakest individual can only win a tournament
    against itself, which never happens when ``tournament_size >= 2``.

    :param fitness: Ranking fitness (see :func:`rank_fitness`), shape ``(population_size,)``
    :param n_selected: Number of winners to return
    :param tournament_size: Contestants per tournament, between 1 and ``population_size``
    :param rng: Source of randomness
    :return: Long tensor of shape ``(n_selected,)`` with the winners' indices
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
    """
    Uniform crossover: every block of genes of the child comes from either parent with probability 1/2.

    With ``block_ids`` mapping each gene to a block (for a neural network: the incoming weights and the bias of
    one neuron, as in ERL's row swap), whole neurons are exchanged, which keeps the features a neuron computes
    intact. Without it, every gene is its own block.

    :param parents_a: First parents, shape ``(n_children, n_params)``
    :param parents_b: Second parents, same shape
    :param rng: Source of randomness
    :param block_ids: Block index of each gene, long tensor of shape ``(n_params,)``, values in ``[0, n_blocks)``
    :return: Children, shape ``(n_children, n_params)``
    """
    n_children, n_params = parents_a.shape
    if block_ids is None:
        take_b = th.as_tensor(rng.random((n_children, n_params)) < 0.5)
    else:
        n_blocks = int(block_ids.max()) + 1
        take_b = th.as_tensor(rng.random((n_children, n_blocks)) < 0.5)[:, block_ids]
    return th.where(take_b, parents_b, parents_a)


def gaussian_mutation(params: th.Tensor, sigma: float, rate: float, rng: np.random.Generator) -> th.Tensor:
    """
    Gaussian mutation: each gene, with probability ``rate``, gets zero-mean Gaussian noise of std ``sigma``.

    :param params: Individuals to mutate, shape ``(n, n_params)``
    :param sigma: Standard deviation of the noise (>= 0)
    :param rate: Probability that a gene is mutated, in [0, 1]
    :param rng: Source of randomness
    :return: Mutated copy of ``params``
    """
    if sigma == 0.0 or rate == 0.0:
        return params.clone()
    shape = tuple(params.shape)
    noise = rng.standard_normal(shape, dtype=np.float32)
    mask = rng.random(shape, dtype=np.float32) < rate
    return params + th.as_tensor(noise * mask, dtype=params.dtype) * sigma


def screen_offspring(children: th.Tensor, scores: th.Tensor, n_keep: int) -> th.Tensor:
    """
    Keep the children a surrogate scores highest (PGPS's critic pre-screening), in their order.

    :param children: Candidate children, shape ``(n_children, n_params)``
    :param scores: Their surrogate fitness (higher is better; a non-finite score below every finite one), shape
        ``(n_children,)``
    :param n_keep: How many to keep, in ``[0, n_children]``
    :return: The rows of ``children`` kept, ascending: long tensor of shape ``(n_keep,)``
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
    One generation of an elitist GA: the ``n_elites`` fittest unchanged (fittest first), then the offspring of two
    tournament winners each (crossed with ``crossover_prob``, else a copy of the first; then mutated), ordered by
    their first parent's fitness, so the last row is the weakest selected parent's. With ``n_candidates`` above 1,
    ``score`` keeps the best of that many times the children (:func:`screen_offspring`).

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
    :return: ``(next_population, elites, parents)``: the elites' indices ``(n_elites,)`` and the offspring's two
        parents' ``(n_offspring, 2)``, in the order of the rows of ``next_population``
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
