"""The champion's challenges of a genetic search (:class:`ChampionChallenges`): each generation's, and the final one."""

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch as th

from sb3_xddpg.common.budget import MAX_UNCHALLENGED_GENERATIONS, StepBudget, episode_limit
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GASettings
from sb3_xddpg.common.duel import play_duel
from sb3_xddpg.common.evaluation import ObservationNormalizer, PopulationEvaluator, PopulationRollout
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.results import INJECTED, ORIGINS, Duel, FinalChallenge

# Reset seeds of the evaluations that select (GA fitness) and of the held-out episodes that choose and estimate
# the champion come from disjoint ranges, so that no held-out episode was ever seen by selection.
SELECTION_SEEDS = (0, 2**31 - 1)
HELD_OUT_SEEDS = (2**31, 2**32 - 1)


class ChampionChallenges:
    """The champion's challenges of :class:`~sb3_xddpg.common.search.GeneticSearch`, which holds this state."""

    settings: GASettings
    budget: StepBudget
    population: th.Tensor
    fitness: th.Tensor
    origins: np.ndarray
    champion: Champion
    champion_origin: int
    generation: int
    generations_since_challenge: int
    rng: np.random.Generator
    _observations: Callable[[], ObservationNormalizer | None]

    @property
    def evaluator(self) -> PopulationEvaluator:
        """The evaluator of the population (the search's)."""
        raise NotImplementedError

    def champion_candidates(self, ranking: th.Tensor, injected_index: int | None) -> list[int]:
        """
        :param ranking: Ranking fitness of the evaluated population
        :param injected_index: Row of the injected actor, or None
        :return: The injected actor (if its fitness is finite), then the fittest others, ``n_champion_candidates`` in all
        """
        order = [int(i) for i in th.sort(ranking, descending=True, stable=True).indices if th.isfinite(ranking[i])]
        if injected_index is not None and injected_index in order:
            order.remove(injected_index)
            order.insert(0, injected_index)
        return order[: self.settings.n_champion_candidates]

    def challenge_champion(
        self,
        rollout: PopulationRollout,
        ranking: th.Tensor,
        injected_index: int | None,
        max_steps: int | None,
        collect_transitions: bool,
        steps: tuple[int, int],
    ) -> Duel | None:
        """
        Choose the champion on held-out episodes, or by the highest fitness ever (``champion_eval_episodes == 0``).

        :param rollout: The generation's evaluation of ``population``
        :param ranking: Its ranking fitness
        :param injected_index: Row of the injected actor, or None
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param steps: The steps so far and the budget of ``learn`` (:meth:`StepBudget.challenge_shape`)
        :return: The duel played, None if none was
        """
        champion = self.champion
        if self.settings.champion_eval_episodes == 0:
            best = int(th.argmax(ranking))
            returns = selection_returns(rollout, best)
            if champion.crown_if_fitter(self.population[best], returns, ranking[best], self.generation):
                self.champion_origin = int(self.origins[best])
            return None
        candidates = [
            row
            for row in self.champion_candidates(ranking, injected_index)
            if not (champion.crowned and th.equal(self.population[row], champion.params))  # it plays as the champion
        ]
        shape = self._challenge_shape(rollout, candidates, steps)
        if shape is None:
            self.generations_since_challenge += 1
            return None
        candidates = candidates[: shape[0]]
        duel = self.duel(self.population[candidates], self.origins[candidates], max_steps, collect_transitions, shape[1])
        duel = replace(duel, rows=candidates)
        self.generations_since_challenge = 0 if duel.trial_episodes else self.generations_since_challenge + 1
        if not duel.trial_episodes and not champion.crowned:  # (a trial that decides nothing crowns no one)
            # No held-out episode fits the budget yet: until one does, the best scalar fitness stands in.
            best = candidates[int(th.argmax(ranking[candidates]))]
            champion.crown(self.population[best], selection_returns(rollout, best), self.generation, held_out=False)
            self.champion_origin = int(self.origins[best])
        return duel

    def _challenge_shape(
        self, rollout: PopulationRollout, candidates: list[int], steps: tuple[int, int]
    ) -> tuple[int, int] | None:
        """:return: The challenge's challengers and episodes each (the first is always played, at least ``(1, 1)``), or None"""
        if not candidates:
            return None
        # Priced at the candidates' episodes in this generation: where episodes grow with the policy, the strongest
        # play the longest. An episode a horizon cut is shorter than the whole held-out one: at least the estimate.
        price = float(np.max(rollout.lengths[candidates].mean(axis=1)))
        if rollout.horizon_cut is not None and rollout.horizon_cut[candidates].any():
            price = max(price, self.budget.episode_length_estimate() or price)
        overdue = self.generations_since_challenge >= MAX_UNCHALLENGED_GENERATIONS
        shape = self.budget.challenge_shape(len(candidates), price, rollout.n_steps, overdue, *steps)
        return shape if self.champion.crowned else shape or (1, 1)

    def duel(
        self,
        challengers: th.Tensor,
        origins: np.ndarray,
        max_steps: int | None,
        collect_transitions: bool,
        n_episodes: int,
        allowance: int | None = None,
    ) -> Duel:
        """
        The challengers and the champion :func:`~sb3_xddpg.common.duel.play_duel` (a non-finite confirmation: warned).

        :param challengers: Flat parameters of the challengers, ``(n, n_params)``
        :param origins: Their origins (:data:`~sb3_xddpg.common.results.ORIGINS`)
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param n_episodes: Held-out trial episodes per row, and a new champion's confirmation episodes
        :param allowance: Held-out steps the whole duel may take for a longer trial (None: no longer trial)
        :return: What was played and decided
        """
        duel = play_duel(
            self.champion,
            challengers,
            self._held_out_rollout,
            n_episodes=n_episodes,
            generation=self.generation,
            max_steps=max_steps,
            collect_transitions=collect_transitions,
            allowance=allowance,
            episode_length=self.budget.episode_length_estimate(),
        )
        if duel.crowned is not None:
            self.champion_origin = int(origins[duel.crowned])
        if duel.unconfirmed is not None:
            warn(
                f"generation {self.generation}: challenger {duel.unconfirmed} of the champion's duel (origin "
                f"{ORIGINS[origins[duel.unconfirmed]]}) won its trial, but its confirmation episodes returned "
                f"{duel.unconfirmed_returns}: an individual with a non-finite return is never the champion, so it was "
                "not crowned (NaN or infinite rewards come from the env, or from a policy whose actions overflow)"
            )
        return duel

    def _held_out_rollout(
        self, params: th.Tensor, max_steps: int | None, collect_transitions: bool, n_episodes: int | None = None
    ) -> PopulationRollout | None:
        """:return: The held-out episodes of ``params`` (``n_episodes`` each, None: the default), None if over ``max_steps``"""
        per_row = self.settings.champion_eval_episodes if n_episodes is None else n_episodes
        total = len(params) * per_row
        if max_steps is not None and max_steps < total:
            return None
        seeds = self.rng.integers(*HELD_OUT_SEEDS, size=(len(params), per_row))
        limit = episode_limit(max_steps, total)
        normalizer = self._observations()
        return self.evaluator.evaluate(params, seeds, normalizer, collect_transitions, limit)

    # The final challenge.

    def final_challengers(self, agent: th.Tensor | None = None) -> tuple[th.Tensor, np.ndarray]:
        """
        :param agent: The learner's actor's flat parameters, which challenge first (None: a GA's, none)
        :return: ``agent``, then the fittest elites by their last fitness, the champion left out, and their origins
        """
        fitness = self.fitness
        order = [int(i) for i in th.argsort(fitness, descending=True, stable=True) if th.isfinite(fitness[i])]
        rows = [i for i in order if not th.equal(self.population[i], self.champion.params)]
        elites = self.population[rows[: self.settings.n_champion_candidates]].clone()
        if agent is None:
            return elites, self.origins[rows[: self.settings.n_champion_candidates]]
        agent_origin = np.array([INJECTED], dtype=np.int8)
        return (
            th.cat([agent.detach().to("cpu", th.float32)[None], elites]),
            np.concatenate([agent_origin, self.origins[rows[: self.settings.n_champion_candidates]]]),
        )

    def play_final_challenge(
        self, total_timesteps: int, num_timesteps: int, collect_transitions: bool, agent: th.Tensor | None = None
    ) -> FinalChallenge:
        """
        The final challenge, once per ``learn``: :meth:`final_challengers` and the champion :meth:`duel`.

        :param total_timesteps: The budget ``learn`` works to
        :param num_timesteps: The steps so far
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param agent: The learner's actor's flat parameters (None: a GA's, none)
        :return: What happened (the algorithm counts it, :meth:`StepBudget.count_final_challenge`)
        """
        budget = self.budget
        before = self.champion.params
        previous = before.clone() if self.champion.crowned else None
        steps_left = budget.steps_left(total_timesteps, num_timesteps)
        size, n_episodes = budget.final_challenge_shape(total_timesteps, steps_left) or (0, 0)
        challengers, origins = self.final_challengers(agent)
        duel = Duel([])
        if len(challengers[:size]):
            allowance = int(self.settings.champion_budget * total_timesteps) - budget.held_out_timesteps
            duel = self.duel(challengers[:size], origins[:size], steps_left, collect_transitions, n_episodes, allowance)
        crowned = self.champion.params is not before
        return FinalChallenge(num_timesteps, duel.played, crowned, previous, duel.trial_episodes)


def selection_returns(rollout: PopulationRollout, row: int) -> th.Tensor:
    """:return: The episode values of ``row`` in the generation's evaluation (its returns without a horizon), as float64"""
    return th.as_tensor(rollout.values[row], dtype=th.float64)
