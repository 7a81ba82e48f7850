"""An individual's *fitness distribution*: the returns of many noise-free episodes, beside its scalar fitness."""

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.evaluation import InProcessEvaluator, ObservationNormalizer, PopulationEvaluator
from sb3_xddpg.common.evaluation.envs import EnvFactory, population_env_factory
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.population import actor_to_vector

# Quantiles reported with every distribution (as columns q05 ... q95 in the study's files).
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass
class FitnessDistribution:
    """
    Episode returns of one individual and their summary statistics.

    :param returns: Undiscounted return of each episode, shape ``(n_episodes,)``
    :param lengths: Length of each episode (None when unknown)
    """

    returns: np.ndarray
    lengths: np.ndarray | None = None
    quantile_levels: tuple[float, ...] = field(default=QUANTILES)

    @property
    def n_episodes(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Population standard deviation of the returns (ddof=0, like numpy's default)."""
        return float(np.std(self.returns))

    @property
    def quantiles(self) -> dict[float, float]:
        """:return: ``{level: value}`` for every level in ``quantile_levels``"""
        values = np.quantile(self.returns, self.quantile_levels)
        return {level: float(v) for level, v in zip(self.quantile_levels, values, strict=True)}

    @property
    def n_steps(self) -> int:
        """Environment steps the estimate took (0 when the lengths are unknown)."""
        return 0 if self.lengths is None else int(np.sum(self.lengths))

    def gap(self, scalar_fitness: float) -> float:
        """
        :param scalar_fitness: The fitness the GA assigned (mean of its few evaluation episodes)
        :return: The overestimation gap, ``scalar_fitness - mean`` (positive: overestimated)
        """
        return float(scalar_fitness) - self.mean

    def summary(self) -> dict[str, float]:
        """:return: ``n_episodes``, ``mean``, ``std`` and ``q05``... as a flat dict (one row of a table)"""
        row: dict[str, float] = {"n_episodes": self.n_episodes, "mean": self.mean, "std": self.std}
        row.update({f"q{round(level * 100):02d}": value for level, value in self.quantiles.items()})
        return row


def distribution_seeds(n_individuals: int, n_episodes: int, seed: int | np.random.Generator | None) -> np.ndarray:
    """
    Reset seeds for distribution estimates: every individual plays the same ``n_episodes`` start states.

    :param n_individuals: Number of individuals estimated together
    :param n_episodes: Episodes per individual
    :param seed: Seed or generator the episode seeds are drawn from
    :return: Integer array of shape ``(n_individuals, n_episodes)``
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    row = rng.integers(0, 2**31 - 1, size=n_episodes)
    return np.tile(row, (n_individuals, 1))


def estimate_population_distributions(
    population: th.Tensor,
    evaluator: PopulationEvaluator,
    n_episodes: int = 50,
    seed: int | np.random.Generator | None = 0,
    normalizer: ObservationNormalizer | None = None,
) -> list[FitnessDistribution]:
    """
    Fitness distributions of many individuals in one batched rollout (counted in no model's ``num_timesteps``).

    :param population: Flat parameters, ``(n_individuals, n_params)`` (rows of a GA / X-DDPG population)
    :param evaluator: The population evaluator (e.g. ``model.population_evaluator``)
    :param n_episodes: Episodes per individual (the paper: 50)
    :param seed: Seed or generator of the episodes' reset seeds
    :param normalizer: Observation normalization of the learner (``ObservationNormalizer.from_model(model)``), or None
    :return: One distribution per row, in row order
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    population = th.as_tensor(population, dtype=th.float32)
    if population.ndim == 1:
        population = population.unsqueeze(0)
    seeds = distribution_seeds(len(population), n_episodes, seed)
    rollout = evaluator.evaluate(population, seeds, normalizer, collect_transitions=False)
    return [FitnessDistribution(rollout.returns[i].copy(), rollout.lengths[i].copy()) for i in range(len(population))]


def env_factory(env: str | EnvFactory) -> EnvFactory:
    """
    :param env: An env id or a function returning a new env (the study's ``env`` arguments)
    :return: A function returning a new env
    :raises ValueError: for anything else
    """
    # The study's own parameter is called env, so the check is here; building the factory is the algorithms' code.
    if not (isinstance(env, str) or callable(env)):
        raise ValueError(f"env must be an env id or a function returning a new gymnasium.Env, got {env!r}")
    return population_env_factory(env, None)


def learner_actor(model: BaseAlgorithm) -> Actor | None:
    """
    :param model: An SB3 algorithm
    :return: The actor its ``predict`` acts with, if it has one of its own (DDPG's, X-DDPG's; not the GA's nor ARS's)
    """
    actor = getattr(model, "actor", None)
    return actor if isinstance(actor, Actor) else None


def _as_actor(individual: th.Tensor | Actor | BasePolicy | BaseAlgorithm, template: Actor | None) -> Actor | None:
    """:return: A DDPG-architecture actor for ``individual``, or None if it is another kind of policy"""
    if isinstance(individual, th.Tensor):
        if template is None:
            raise ValueError("A population row needs `model` (a GA / XDDPG) or `template` to know its architecture")
        return template
    if isinstance(individual, BaseAlgorithm):
        individual = individual.policy
    if isinstance(individual, Actor):
        return individual
    actor = getattr(individual, "actor", None)
    return actor if isinstance(actor, Actor) else None


def rollout_policy(
    policy: BasePolicy,
    env_fn: EnvFactory,
    seeds: np.ndarray,
    normalizer: ObservationNormalizer | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """
    Play one noise-free episode per seed with any SB3 policy, in lockstep (one batched ``predict`` per step).

    :param policy: An SB3 policy (``predict(obs, deterministic=True)``)
    :param env_fn: Returns a new environment
    :param seeds: Reset seeds, shape ``(n_episodes,)``
    :param normalizer: Applied to the observations before ``predict``, or None
    :return: Returns and lengths, each of shape ``(n_episodes,)``
    """
    envs = [env_fn() for _ in seeds]
    try:
        observations = np.asarray([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds, strict=True)], dtype=np.float32)
        returns = np.zeros(len(envs))
        lengths = np.zeros(len(envs), dtype=np.int64)
        active = np.ones(len(envs), dtype=bool)
        while active.any():
            inputs = observations if normalizer is None else normalizer(observations)
            actions, _ = policy.predict(inputs, deterministic=True)
            if isinstance(envs[0].action_space, spaces.Box):
                # predict() rescales squashed actions; clip as SB3's evaluate_policy does through VecEnv.
                actions = np.clip(actions, envs[0].action_space.low, envs[0].action_space.high)
            for k in np.flatnonzero(active):
                obs, reward, terminated, truncated, _ = envs[k].step(actions[k])
                observations[k] = obs
                returns[k] += float(reward)
                lengths[k] += 1
                if terminated or truncated:
                    active[k] = False
        return returns, lengths
    finally:
        for e in envs:
            e.close()


def estimate_fitness_distribution(
    individual: th.Tensor | Actor | BasePolicy | BaseAlgorithm,
    env: str | EnvFactory,
    n_episodes: int = 50,
    seed: int | np.random.Generator | None = 0,
    model: BaseAlgorithm | None = None,
    template: Actor | None = None,
    normalizer: ObservationNormalizer | None = None,
    max_envs: int = 128,
) -> FitnessDistribution:
    """
    The fitness distribution of one individual: ``n_episodes`` noise-free episodes in ``env``.

    :param individual: A population row (flat parameters; needs ``model`` or ``template``), an SB3 TD3/DDPG
        ``Actor`` (e.g. ``model.champion``), an SB3 policy or an SB3 algorithm (its policy plays)
    :param env: Env id or a function returning a new environment
    :param n_episodes: Number of episodes (the paper: 50)
    :param seed: Seed or generator of the episodes' reset seeds
    :param model: The GA / XDDPG the row comes from (gives the architecture), if ``individual`` is a row
    :param template: An actor of the row's architecture, instead of ``model``
    :param normalizer: Observation normalization to apply (e.g. ``ObservationNormalizer.from_model(model)``), or None
    :param max_envs: Most environments alive at once for actor-based individuals
    :return: The episode returns and their statistics
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if template is None and isinstance(model, EvolutionaryAlgorithm):
        template = model.new_actor()
    env_fn = env_factory(env)
    actor = _as_actor(individual, template)
    if actor is not None:
        params = individual if isinstance(individual, th.Tensor) else actor_to_vector(actor)
        evaluator = InProcessEvaluator(env_fn, actor, max_envs=max_envs)
        try:
            return estimate_population_distributions(params, evaluator, n_episodes, seed, normalizer)[0]
        finally:
            evaluator.close()
    policy = individual.policy if isinstance(individual, BaseAlgorithm) else individual
    assert isinstance(policy, BasePolicy)
    seeds = distribution_seeds(1, n_episodes, seed)[0]
    returns, lengths = rollout_policy(policy, env_fn, seeds, normalizer)
    return FitnessDistribution(returns, lengths)


def estimate_fitness_distributions(
    individuals: Sequence[Actor],
    env: str | EnvFactory,
    n_episodes: int = 50,
    seed: int | np.random.Generator | None = 0,
    normalizer: ObservationNormalizer | None = None,
    max_envs: int = 128,
) -> list[FitnessDistribution]:
    """
    Fitness distributions of several actors of one architecture, all episodes batched.

    :param individuals: SB3 TD3/DDPG actors sharing an architecture
    :param env: Env id or a function returning a new environment
    :param n_episodes: Episodes per individual
    :param seed: Seed or generator of the episodes' reset seeds (every individual plays the same episodes)
    :param normalizer: Observation normalization to apply, or None
    :param max_envs: Most environments alive at once
    :return: One distribution per actor
    """
    if not individuals:
        return []
    evaluator = InProcessEvaluator(env_factory(env), individuals[0], max_envs=max_envs)
    try:
        population = th.stack([actor_to_vector(a) for a in individuals])
        return estimate_population_distributions(population, evaluator, n_episodes, seed, normalizer)
    finally:
        evaluator.close()
