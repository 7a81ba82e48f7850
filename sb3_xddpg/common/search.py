"""
The genetic search of :class:`~sb3_xddpg.GA` and :class:`~sb3_xddpg.XTD3` (so XDDPG), ``model.search``: the
population, its random generator, its evaluator, the operators and the champion, and a generation's steps. What it
may spend is its :class:`~sb3_xddpg.common.budget.StepBudget`'s to say, the champion's record
:mod:`~sb3_xddpg.common.champion`'s, and what a generation did :mod:`~sb3_xddpg.common.results`'.
"""

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.budget import MAX_UNCHALLENGED_GENERATIONS, StepBudget, episode_limit
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GASettings
from sb3_xddpg.common.duel import play_duel
from sb3_xddpg.common.evaluation import ObservationNormalizer, PendingEvaluation, PopulationEvaluator, PopulationRollout
from sb3_xddpg.common.genetic import rank_fitness, reproduce
from sb3_xddpg.common.population import StackedActor, initial_population, vector_to_actor
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.results import (
    GUIDED,
    INITIAL,
    INJECTED,
    OFFSPRING,
    ORIGINS,
    UNKNOWN,
    Duel,
    FinalChallenge,
    GenerationResult,
    guided_rows,
)

#: The largest magnitude a parameter set through ``model.population`` may have: the square root of float32's largest
#: value, above which the product of two parameters (a layer's weight times the previous layer's) overflows to inf.
MAX_PARAMETER = float(np.sqrt(np.finfo(np.float32).max))


def check_population(population: Any, shape: tuple[int, ...]) -> None:
    """
    :param population: What ``model.population`` is set to
    :param shape: The population's shape, ``(population_size, n_params)``
    :raises ValueError: naming ``population``, unless it is a dense float32 tensor of ``shape`` with values (not a
        ``meta`` tensor) that are all finite and of magnitude below :data:`MAX_PARAMETER`: a row that is not acts NaN
        or infinite, which no generation can rank or train on
    """
    if (
        not isinstance(population, th.Tensor)
        or tuple(population.shape) != shape
        or population.dtype != th.float32
        or population.is_meta
        or population.layout != th.strided
    ):
        kind = type(population).__name__
        if isinstance(population, th.Tensor):
            layout = "" if population.layout == th.strided else f"{str(population.layout).split('.')[-1]} "
            kind = f"{'meta ' if population.is_meta else ''}{layout}tensor of dtype {population.dtype}"
        raise ValueError(
            f"population must be a float32 tensor of shape {shape} (population_size, n_params), dense and holding "
            f"values (not a meta tensor), got a {kind} of shape {tuple(getattr(population, 'shape', ()))}"
        )
    values = population.detach()
    bad = (~th.isfinite(values) | (values.abs() >= MAX_PARAMETER)).any(dim=1)
    if bad.any():
        rows = th.nonzero(bad).flatten().tolist()
        raise ValueError(
            f"population must hold finite parameters of magnitude below {MAX_PARAMETER:.3g} (above it a layer's "
            f"product overflows float32), got NaN, infinite or larger values in rows {rows}: such a row would act NaN"
        )


# Reset seeds of the evaluations that select (GA fitness) and of the held-out episodes that choose and estimate
# the champion come from disjoint ranges, so that no held-out episode was ever seen by selection.
SELECTION_SEEDS = (0, 2**31 - 1)
HELD_OUT_SEEDS = (2**31, 2**32 - 1)


class GeneticSearch:
    """
    The population and the generation of a GA or an X-DDPG, held by the algorithm as ``model.search``.

    State: ``population`` ``(population_size, n_params)``, ``fitness`` (the last scalar fitness of each row, NaN
    for an offspring not evaluated yet; the model's ``population_fitness``), ``champion`` (the
    :class:`~sb3_xddpg.common.champion.Champion`, the model's ``champion_state``), ``generation``, and ``rng``, the
    generator all genetic randomness comes from (the model's ``ga_rng``). SB3's ``save`` pickles the search as its
    generation and generator (:meth:`__getstate__`); its tensors are the model's torch variables.

    **The champion** (``model.champion``, what a user deploys) is chosen on held-out episodes, never by the scalar
    fitness selection used (see :meth:`challenge_champion`); with ``champion_eval_episodes=0`` it is instead the
    individual with the highest scalar fitness ever seen (the paper's "best in history", an overestimate: its
    fitness is the largest of many noisy means).

    :param seed: The seed of ``rng``
    """

    def __init__(self, seed: int | None) -> None:
        self.generation = 0
        self.rng = np.random.default_rng(seed)
        self.generations_without_guided_elite = 0
        self.generations_since_challenge = 0

    def __getstate__(self) -> dict[str, Any]:
        return {
            "generation": self.generation,
            "rng": self.rng,
            "origins": self.origins,
            "champion_origin": self.champion_origin,
            "generations_without_guided_elite": self.generations_without_guided_elite,
            "generations_since_challenge": self.generations_since_challenge,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        # A state saved before they were kept: no generation without a guided elite or a challenge, the origins
        # unknown (see setup).
        self.generations_without_guided_elite = 0
        self.generations_since_challenge = 0
        self.origins, self.champion_origin = np.zeros(0, dtype=np.int8), UNKNOWN
        self.__dict__.update(state)

    def setup(
        self,
        settings: GASettings,
        template: Actor,
        budget: StepBudget,
        make_evaluator: Callable[[], PopulationEvaluator],
        observations: Callable[[], ObservationNormalizer | None],
        make_actor: Callable[[], Actor],
    ) -> None:
        """
        Make the population state (``load`` then puts the saved tensors in place) and take what the search uses.

        :param settings: The GA's settings
        :param template: An actor of the population's architecture (the initial rows are made from it)
        :param budget: The step budget the search spends
        :param make_evaluator: Builds the population's evaluator (on first use, and again after :meth:`close_evaluator`)
        :param observations: The observation normalization of the moment (the learner's frozen VecNormalize statistics)
        :param make_actor: Makes a new actor of the population's architecture (for :meth:`individual`)
        """
        self.settings, self.budget = settings, budget
        self._make_evaluator, self._observations, self._make_actor = make_evaluator, observations, make_actor
        self.population = initial_population(template, settings.population_size)
        self.fitness = th.full((settings.population_size,), th.nan, dtype=th.float64)
        self.champion = Champion(self.population[0])
        if not hasattr(self, "origins"):  # a new search: the initial population
            self.origins = np.full(settings.population_size, INITIAL, dtype=np.int8)
            self.champion_origin = INITIAL
        elif len(self.origins) != settings.population_size:  # a state saved without them
            self.origins = np.full(settings.population_size, UNKNOWN, dtype=np.int8)
        self.block_ids = StackedActor(template).block_ids()
        self._evaluator: PopulationEvaluator | None = None
        self.last_generation: GenerationResult | None = None

    @property
    def evaluator(self) -> PopulationEvaluator:
        """The evaluator of the population, built on first use."""
        if self._evaluator is None:
            self._evaluator = self._make_evaluator()
        return self._evaluator

    def close_evaluator(self) -> None:
        """Release the evaluation environments and workers (a later evaluation builds them again)."""
        if self._evaluator is not None:
            self._evaluator.close()
            self._evaluator = None

    def set_population(self, population: th.Tensor) -> None:
        """
        Replace the population by a copy of ``population`` (checked by :func:`check_population`); the caller's
        tensor is never written to. The new rows' fitness is unknown (NaN) until a generation evaluates them, so that
        the final challenge takes none of them for an elite, and their origins are ``unknown``.

        :param population: The new rows, ``(population_size, n_params)``
        :raises ValueError: naming ``population``; the population is then unchanged
        """
        check_population(population, tuple(self.population.shape))
        self.population = population.detach().to("cpu").clone(memory_format=th.contiguous_format)
        self.fitness = th.full_like(self.fitness, th.nan)
        self.origins = np.full(len(self.population), UNKNOWN, dtype=np.int8)

    def individual(self, params: th.Tensor, device: th.device | str) -> Actor:
        """
        :param params: Flat parameters, e.g. a row of ``population``
        :param device: The device of the actor
        :return: A new SB3 actor with a copy of these parameters (editing it changes neither ``params`` nor the model)
        """
        actor = self._make_actor().to(device)
        vector_to_actor(params, actor)
        return actor.eval()

    # A generation: start_generation, evaluate, finish_generation.

    def start_generation(self, injected: th.Tensor | None = None) -> tuple[int | None, np.ndarray]:
        """
        Inject ``injected`` into the last row of the population (it holds the offspring of the weakest selected
        parent and is never an elite) and draw the evaluation seeds. The population must not change until
        :meth:`finish_generation` receives its evaluation. With ``common_random_numbers`` every row gets the same
        seeds (episode ``j`` of every individual starts from the same state), so that the differences of fitness
        selection acts on are differences of policy, not of luck in the start states.

        :param injected: Flat parameters of an actor to inject (the learner's in X-DDPG), or None
        :return: The row of the injected actor (None if none) and the seeds, ``(population_size, n_eval_episodes)``
        """
        size = self.settings.population_size
        injected_index = None
        if injected is not None:
            injected_index = size - 1
            self.population[injected_index] = injected.detach().to("cpu", th.float32)
            self.origins[injected_index] = INJECTED
        rows = 1 if self.settings.common_random_numbers else size
        seeds = self.rng.integers(*SELECTION_SEEDS, size=(rows, self.settings.n_eval_episodes))
        return injected_index, np.repeat(seeds, size // rows, axis=0)

    def guide_offspring(
        self, train: Callable[[th.Tensor], th.Tensor], fraction: float, *, patience: int = 0
    ) -> tuple[list[int], list[int]]:
        """
        Let ``train`` change a ``fraction`` of the offspring before they are evaluated: the first
        ``round(fraction * n)`` of the ``n`` offspring rows, the last row left out (the injected actor's). Their fitness
        is their real return, like everyone's, so selection alone keeps or drops them. A row that ``train`` gives back
        with a non-finite parameter keeps the parameters crossover and mutation gave it, and its origin.

        With a ``patience``, the share follows selection: after ``patience`` generations with guided rows in a row in
        which none of them became an elite (``generations_without_guided_elite``), only the first row is trained, a
        probe, until a guided row is an elite again; the other rows stay the offspring of crossover and mutation.

        :param train: Maps offspring rows ``(k, n_params)`` to their trained parameters (X-DDPG: actor-gradient steps
            on the learner's critic)
        :param fraction: The share of the offspring to train, in [0, 1]
        :param patience: Generations without a guided elite before the share falls to the probe (0: never)
        :return: The rows trained, marked ``guided`` in ``origins``, and the rows whose training was refused since it
            gave non-finite parameters
        """
        first, last = self.settings.n_elites, self.settings.population_size - 1
        rows = list(range(first, first + min(round(fraction * (last - first)), last - first)))
        if patience and self.generations_without_guided_elite >= patience:
            rows = rows[:1]
        if not rows:
            return [], []
        trained = train(self.population[rows].clone()).detach().to("cpu", th.float32)
        finite = th.isfinite(trained).all(dim=1)
        guided = [row for row, ok in zip(rows, finite.tolist(), strict=True) if ok]
        self.population[guided] = trained[finite]
        self.origins[guided] = GUIDED
        return guided, sorted(set(rows) - set(guided))

    def submit(self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None) -> PendingEvaluation:
        """
        :param seeds: What :meth:`start_generation` drew
        :param collect_transitions: Whether to keep the transitions
        :param max_steps: Steps the evaluation may take (None: no limit); its episodes are truncated to fit
        :return: The handle of the evaluation of every individual's ``n_eval_episodes`` episodes, without noise
        """
        return self.evaluator.submit(*self._request(seeds, collect_transitions, max_steps))

    def evaluate(self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None) -> PopulationRollout:
        """:meth:`submit`, waiting for it; the parameters are :meth:`submit`'s."""
        return self.evaluator.evaluate(*self._request(seeds, collect_transitions, max_steps))

    def _request(
        self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None
    ) -> tuple[th.Tensor, np.ndarray, ObservationNormalizer | None, bool, int | None]:
        """:return: The evaluator's arguments for the population's evaluation (the parameters are :meth:`submit`'s)"""
        return self.population, seeds, self._observations(), collect_transitions, episode_limit(max_steps, seeds.size)

    def finish_generation(
        self,
        rollout: PopulationRollout,
        injected_index: int | None,
        gradient_steps_during_evaluation: int = 0,
        max_steps: int | None = None,
        collect_transitions: bool = False,
        n_candidates: int = 1,
        score: Callable[[th.Tensor], th.Tensor] | None = None,
        *,
        num_timesteps: int,
        total_timesteps: int,
    ) -> GenerationResult:
        """
        The rest of a generation, given the evaluation of the population :meth:`start_generation` left: the mean
        returns as fitness, ranked once (a NaN or infinite fitness below every finite one, never the champion), the
        champion challenged (:meth:`challenge_champion`), then the elites kept and the others replaced by offspring
        (:func:`~sb3_xddpg.common.genetic.reproduce`). A generation whose episodes the budget cut changes neither
        the population nor the champion. Its steps are counted (:meth:`StepBudget.count_generation`).

        :param rollout: The evaluation of ``population``
        :param injected_index: What :meth:`start_generation` returned
        :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation
        :param max_steps: The generation's step budget (None: no limit)
        :param collect_transitions: Whether the held-out episodes' transitions are kept too
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children (X-DDPG: the learner's critic), with ``n_candidates`` above 1
        :param num_timesteps: The steps so far (the evaluation's not counted yet)
        :param total_timesteps: The budget of ``learn`` (0: unknown)
        :return: What happened; also kept as ``last_generation``
        """
        ranking = rank_fitness(th.as_tensor(rollout.fitness, dtype=th.float64))
        evaluated, evaluated_origins = self.population, self.origins.copy()
        cut = rollout.n_cut > 0
        duel: Duel | None = None
        # Truncated episodes say little about an individual: a cut generation keeps the population and the champion.
        elites, parents = th.arange(self.settings.population_size), th.zeros((0, 2), dtype=th.long)
        if not cut:
            left = None if max_steps is None else max_steps - rollout.n_steps
            steps = (num_timesteps, total_timesteps)
            duel = self.challenge_champion(rollout, ranking, injected_index, left, collect_transitions, steps)
            elites, parents = self._reproduce(evaluated, ranking, rollout.fitness, n_candidates, score)
        origins = self.origins.copy() if cut else self._next_origins(elites)
        compared = injected_index is not None and not cut
        result = GenerationResult(
            generation=self.generation,
            population=evaluated.clone(),
            fitness=rollout.fitness,
            ranking_fitness=ranking,
            rollout=rollout,
            injected_index=injected_index,
            elites=elites,
            parents=parents,
            gradient_steps_during_evaluation=gradient_steps_during_evaluation,
            held_out=[] if duel is None else duel.played,
            cut_by_budget=cut,
            injected_beaten=compared and self.champion.beats(evaluated[injected_index], ranking[injected_index]),
            injected_beaten_by_elite=compared
            and self.generation > 0
            and self.settings.n_elites > 0
            and bool(ranking[0] > ranking[injected_index]),
            injected_beaten_in_duel=compared
            and duel is not None
            and duel.rows[:1] == [injected_index]  # the injected actor challenges first when it challenges
            and duel.champion_beat(0),
            origins=evaluated_origins,
            generations_since_challenge=self.generations_since_challenge,
        )
        if not cut:
            self._count_guided_elites(evaluated_origins, elites)
        self.origins = origins
        self.generation += 1
        self.last_generation = result
        return result

    def _reproduce(
        self,
        evaluated: th.Tensor,
        ranking: th.Tensor,
        fitness: np.ndarray,
        n_candidates: int,
        score: Callable[[th.Tensor], th.Tensor] | None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        Replace the population by the next one: the elites, then the offspring, whose fitness is unknown (NaN).

        :param evaluated: The evaluated population
        :param ranking: Its ranking fitness
        :param fitness: Its scalar fitness
        :param n_candidates: See :meth:`finish_generation`
        :param score: See :meth:`finish_generation`
        :return: The rows kept as elites and each offspring's two parents
        """
        settings = self.settings
        next_population, elites, parents = reproduce(
            evaluated,
            ranking,
            n_elites=settings.n_elites,
            tournament_size=settings.tournament_size,
            crossover_prob=settings.crossover_prob,
            mutation_sigma=settings.mutation_sigma,
            mutation_rate=settings.mutation_rate,
            rng=self.rng,
            block_ids=self.block_ids,
            n_candidates=n_candidates,
            score=score,
        )
        self.population = next_population
        offspring = th.full((settings.population_size - settings.n_elites,), th.nan, dtype=th.float64)
        self.fitness = th.cat([th.as_tensor(fitness, dtype=th.float64)[elites], offspring])
        return elites, parents

    def _count_guided_elites(self, origins: np.ndarray, elites: th.Tensor) -> None:
        """Update ``generations_without_guided_elite`` after a selection of a population with ``origins``: reset when a
        row guided in this generation (an offspring row, not an elite kept from the last) is an elite, one more when
        guided rows were evaluated and none is, unchanged in a generation without guided rows."""
        guided = guided_rows(origins, self.settings.n_elites)
        if guided.size:
            made_elite = bool(np.isin(guided, elites.numpy()).any())
            self.generations_without_guided_elite = 0 if made_elite else self.generations_without_guided_elite + 1

    def _next_origins(self, elites: th.Tensor) -> np.ndarray:
        """:return: The origins of the next population: the elites keep theirs, the rest are offspring"""
        offspring = np.full(self.settings.population_size - len(elites), OFFSPRING, dtype=np.int8)
        return np.concatenate([self.origins[elites.numpy()], offspring])

    # The champion's challenges.

    def champion_candidates(self, ranking: th.Tensor, injected_index: int | None) -> list[int]:
        """
        :param ranking: Ranking fitness of the evaluated population (see :func:`~sb3_xddpg.common.genetic.rank_fitness`)
        :param injected_index: Row of the injected actor, or None
        :return: The rows that challenge the champion: the injected actor (if its fitness is finite), then the
            fittest others, ``n_champion_candidates`` rows in all, none with a non-finite fitness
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
        Choose the champion on held-out episodes (``champion_eval_episodes > 0``), or by the highest scalar
        fitness ever seen (``champion_eval_episodes == 0``, no extra episode).

        With held-out episodes, in a generation whose challenge fits ``champion_budget``
        (:meth:`StepBudget.challenge_shape`, which may take fewer challengers and episodes than the settings;
        always the first that has no champion yet): the :meth:`champion_candidates` and the champion :meth:`duel` on
        seeds selection never uses; ``generations_since_challenge`` counts the generations since a challenge decided. A
        new champion's ``fitness`` is the mean of fresh episodes played after it was crowned, and grows by
        ``champion_eval_episodes`` each generation it keeps the title; they decide nothing, so that it is an unbiased
        estimate of its mean return (the user guide's "The champion" says why). Truncated by the budget, held-out
        episodes decide nothing.

        :param rollout: The generation's evaluation of ``population``
        :param ranking: Its ranking fitness (see :func:`~sb3_xddpg.common.genetic.rank_fitness`)
        :param injected_index: Row of the injected actor, or None
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param steps: The steps so far and the budget of ``learn`` (:meth:`StepBudget.challenge_shape`)
        :return: The duel played, None if none was
        """
        champion = self.champion
        if self.settings.champion_eval_episodes == 0:
            best = int(th.argmax(ranking))
            returns = _selection_returns(rollout, best)
            if champion.crown_if_fitter(self.population[best], returns, ranking[best], self.generation):
                self.champion_origin = int(self.origins[best])
            return None
        candidates = [
            row
            for row in self.champion_candidates(ranking, injected_index)
            if not (champion.crowned and th.equal(self.population[row], champion.params))  # it plays as the champion
        ]
        shape = None
        if candidates:
            # Priced at the candidates' episodes in this generation: where episodes grow with the policy, the strongest
            # play the longest.
            price = float(np.max(rollout.lengths[candidates].mean(axis=1)))
            overdue = self.generations_since_challenge >= MAX_UNCHALLENGED_GENERATIONS
            shape = self.budget.challenge_shape(len(candidates), price, rollout.n_steps, overdue, *steps)
            if not champion.crowned:  # the first challenge is always played, at least one episode of one challenger
                shape = shape or (1, 1)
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
            champion.crown(self.population[best], _selection_returns(rollout, best), self.generation, held_out=False)
            self.champion_origin = int(self.origins[best])
        return duel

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
        The challengers and the champion :func:`~sb3_xddpg.common.duel.play_duel` on held-out episodes; a challenger
        that won its trial but whose confirmation episodes returned a non-finite value is not crowned, and a warning
        names it.

        :param challengers: Flat parameters of the challengers, ``(n, n_params)``
        :param origins: Their origins (:data:`~sb3_xddpg.common.results.ORIGINS`), for a challenger crowned
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param n_episodes: Held-out trial episodes per row, and a new champion's confirmation episodes
        :param allowance: Held-out steps the whole duel may take for a longer trial (the final challenge; None: no
            round beyond ``n_episodes``)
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
        """
        :param params: Rows to evaluate, ``(n, n_params)``
        :param max_steps: Steps the episodes may take (None: no limit)
        :param collect_transitions: Whether to keep the transitions
        :param n_episodes: Held-out episodes per row (None: ``champion_eval_episodes``)
        :return: ``n_episodes`` held-out episodes of each row, None if they cannot fit ``max_steps`` (not played)
        """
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
        :return: The rows that may challenge the champion at the end of ``learn``, best first: ``agent``, then the
            population's fittest elites by their last scalar fitness, ``n_champion_candidates`` at most, the champion
            left out, ``(n, n_params)``, and their origins; :meth:`StepBudget.final_challenge_shape` says how many of
            them play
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
        The deployed-policy rule: the challengers and episodes of :meth:`StepBudget.final_challenge_shape` (the
        first of :meth:`final_challengers`, the learner's actor first) and the champion duel (:meth:`duel`) within the
        budget left, their trial lengthened by rounds of one more episode
        each while what is left of ``champion_budget * total_timesteps`` allows; its episodes count as environment
        steps. Played once per ``learn``, when :meth:`StepBudget.final_challenge_due` (a ``learn`` that a callback
        stops, or whose budget never had room for it, plays none).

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


def _selection_returns(rollout: PopulationRollout, row: int) -> th.Tensor:
    """:return: The returns of ``row`` in the generation's evaluation, as float64"""
    return th.as_tensor(rollout.returns[row], dtype=th.float64)
