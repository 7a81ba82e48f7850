import numpy as np
import pytest
import torch as th

from sb3_xddpg.common.genetic import (
    elite_indices,
    fittest,
    gaussian_mutation,
    rank_fitness,
    reproduce,
    tournament_selection,
    uniform_crossover,
)

# reproduce()'s options for the elitism test: 3 elites, tournaments of 3.
OPTIONS = dict(n_elites=3, tournament_size=3, crossover_prob=0.5, mutation_sigma=0.1, mutation_rate=0.5)


def test_rank_fitness_puts_non_finite_last():
    fitness = th.tensor([1.0, float("nan"), -5.0, float("inf"), float("-inf")])
    ranked = rank_fitness(fitness)
    assert ranked[0] == 1.0 and ranked[2] == -5.0
    assert th.all(ranked[[1, 3, 4]] == -th.inf)
    assert elite_indices(ranked, 2).tolist() == [0, 2]


def test_elite_indices_fittest_first():
    fitness = th.tensor([3.0, 9.0, 1.0, 7.0])
    assert elite_indices(fitness, 3).tolist() == [1, 3, 0]


def test_tournament_selection_prefers_fitter_individuals():
    fitness = th.arange(10, dtype=th.float32)
    rng = np.random.default_rng(0)
    winners = tournament_selection(fitness, 10_000, tournament_size=3, rng=rng)
    counts = np.bincount(winners.numpy(), minlength=10)
    # The weakest two can never win a 3-way tournament without replacement; wins grow with fitness.
    assert counts[0] == 0 and counts[1] == 0
    assert np.all(np.diff(counts[2:]) > 0)
    # Exact expectation for the best: it wins whenever drawn, P = 3/10.
    assert abs(counts[9] / 10_000 - 0.3) < 0.02


def test_tournament_of_size_one_is_uniform():
    rng = np.random.default_rng(1)
    winners = tournament_selection(th.arange(4, dtype=th.float32), 8_000, tournament_size=1, rng=rng)
    counts = np.bincount(winners.numpy(), minlength=4)
    assert np.all(np.abs(counts / 8_000 - 0.25) < 0.03)


def test_uniform_crossover_takes_whole_blocks_from_either_parent():
    a = th.zeros(50, 6)
    b = th.ones(50, 6)
    block_ids = th.tensor([0, 0, 1, 1, 1, 2])
    children = uniform_crossover(a, b, np.random.default_rng(0), block_ids)
    for child in children:
        for block in range(3):
            genes = child[block_ids == block]
            assert th.all(genes == genes[0])  # a block never mixes parents
    share_b = children.mean().item()
    assert 0.35 < share_b < 0.65
    genewise = uniform_crossover(a, b, np.random.default_rng(0))
    assert set(genewise.unique().tolist()) == {0.0, 1.0}


def test_gaussian_mutation_rate_and_sigma():
    params = th.zeros(20, 5_000)
    mutated = gaussian_mutation(params, sigma=0.5, rate=0.1, rng=np.random.default_rng(0))
    changed = mutated != 0
    assert abs(changed.float().mean().item() - 0.1) < 0.01
    assert abs(mutated[changed].std().item() - 0.5) < 0.02
    assert th.equal(params, th.zeros(20, 5_000))  # pure: the input is untouched
    assert th.equal(gaussian_mutation(params, 0.0, 0.5, np.random.default_rng(0)), params)


def test_reproduce_keeps_elites_unchanged_and_orders_offspring():
    rng = np.random.default_rng(0)
    population = th.randn(10, 30)
    fitness = th.tensor([5.0, 1.0, 9.0, 3.0, 7.0, 0.0, 2.0, 8.0, 4.0, 6.0])
    next_population, elites, parents = reproduce(population, fitness, rng=rng, **OPTIONS)
    assert elites.tolist() == [2, 7, 4]
    assert th.equal(next_population[:3], population[[2, 7, 4]])
    assert next_population.shape == population.shape
    assert parents.shape == (7, 2)
    first_parent_fitness = fitness[parents[:, 0]]
    assert th.all(first_parent_fitness[:-1] >= first_parent_fitness[1:])
    # Offspring are mutated: none is an exact copy of a member of the population.
    for child in next_population[3:]:
        assert not any(th.equal(child, row) for row in population)


@pytest.mark.parametrize("seed", [0, 1])
def test_reproduce_is_deterministic_for_a_seed(seed):
    population, fitness = th.randn(6, 12), th.randn(6)
    options = dict(n_elites=1, tournament_size=2, crossover_prob=0.5, mutation_sigma=0.1, mutation_rate=0.5)
    a = reproduce(population, fitness, rng=np.random.default_rng(seed), **options)[0]
    b = reproduce(population, fitness, rng=np.random.default_rng(seed), **options)[0]
    assert th.equal(a, b)


def test_fittest_is_the_first_best_finite_fitness():
    assert fittest(np.array([np.nan, 1.0, np.inf, 3.0, 3.0])) == (3, 3.0)
    assert fittest(np.array([np.nan, -np.inf])) is None
