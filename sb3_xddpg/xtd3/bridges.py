"""
The bridges between X-DDPG's learner and the population: :class:`LearnerBridge`, the learner's side, and the
operations on networks it uses (see the user guide's "What happens in a generation").
"""

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import torch as th
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.td3.policies import Actor, TD3Policy

from sb3_xddpg.common.buffers import SplitReplayBuffer
from sb3_xddpg.common.checks import PULL_TARGETS
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor
from sb3_xddpg.common.results import GenerationResult
from sb3_xddpg.common.search import GeneticSearch
from sb3_xddpg.xtd3.fitness import critic_value


def non_finite_networks(**networks: th.nn.Module) -> list[str]:
    """
    :param networks: Networks by name (the learner's ``actor`` and ``critic``)
    :return: The names of those with a NaN or infinite parameter, in the order given
    """
    return [name for name, network in networks.items() if not all(th.isfinite(p).all() for p in network.parameters())]


def train_on_critic(
    rows: th.Tensor,
    actor: Actor,
    critic: ContinuousCritic,
    sample_observations: Callable[[], th.Tensor],
    n_steps: int,
    learning_rate: float,
) -> th.Tensor:
    """
    Each row takes ``n_steps`` Adam steps of its own that raise ``critic``'s first Q; ``critic`` does not change.

    :param rows: Flat parameters of the actors to train, ``(k, n_params)``
    :param actor: An actor of their architecture (the learner's: its device is theirs while they train)
    :param critic: The critic whose ``q1_forward`` they climb
    :param sample_observations: A batch of observations (replay states, normalized as the learner sees them)
    :param n_steps: Gradient steps per row
    :param learning_rate: The learning rate of each row's optimizer
    :return: The rows after training, float32 on the CPU
    """
    student = copy.deepcopy(actor)
    frozen = [parameter for parameter in critic.parameters() if parameter.requires_grad]
    for parameter in frozen:
        parameter.requires_grad_(False)
    trained = []
    try:
        for row in rows:
            vector_to_actor(row, student)
            optimizer = th.optim.Adam(student.parameters(), lr=learning_rate)
            for _ in range(n_steps):
                observations = sample_observations()
                loss = -critic.q1_forward(observations, student(observations)).mean()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
            trained.append(actor_to_vector(student))
    finally:
        for parameter in frozen:
            parameter.requires_grad_(True)
    return th.stack(trained)


def score_on_critic(rows: th.Tensor, actor: Actor, critic: ContinuousCritic, observations: th.Tensor) -> th.Tensor:
    """
    :param rows: Flat parameters of actors, ``(k, n_params)``
    :param actor: An actor of their architecture (the learner's: its device is theirs while they are scored)
    :param critic: The critic whose ``q1_forward`` scores them
    :param observations: The states every row is scored on (replay states, normalized as the learner sees them)
    :return: Each row's mean first Q over ``observations``, ``(k,)`` float64 on the CPU
    """
    scorer = copy.deepcopy(actor)
    scores = th.empty(len(rows), dtype=th.float64)
    with th.no_grad():
        for i, row in enumerate(rows):
            vector_to_actor(row, scorer)
            scores[i] = critic.q1_forward(observations, scorer(observations)).mean().double().cpu()
    return scores


def pull_toward(actor: Actor, target: th.Tensor, fraction: float) -> None:
    """
    Move ``actor``'s parameters ``fraction`` of the way toward ``target`` (a soft update), in place.

    :param actor: The actor to move
    :param target: Flat parameters to move toward, in ``actor.parameters()`` order
    :param fraction: How far, in [0, 1]
    """
    own = actor_to_vector(actor)
    vector_to_actor((1 - fraction) * own + fraction * target.to(own.dtype), actor)


def beaten_by_champion(result: GenerationResult) -> bool:
    """:return: Whether the champion's held-out mean beat the injected actor's fitness (``pull_target="champion"``)"""
    return result.champion_fitness > result.injected_fitness


def beaten_in_duel(result: GenerationResult) -> bool:
    """:return: Whether the champion beat the injected actor in the generation's held-out duel (``"duel"``)"""
    return result.duel_injected_mean is not None and result.duel_champion_mean > result.duel_injected_mean


def beaten_by_elite(result: GenerationResult) -> bool:
    """:return: Whether the last generation's fittest beat the injected actor in this one (``"elite"``)"""
    return result.elite_fitness is not None and result.elite_fitness > result.injected_fitness


#: Each ``pull_target``'s rule: whether the target beat the injected actor in a generation.
PULL_RULES: dict[str, Callable[[GenerationResult], bool]] = dict(
    champion=beaten_by_champion, duel=beaten_in_duel, elite=beaten_by_elite
)
assert tuple(PULL_RULES) == PULL_TARGETS


def champion_lead(result: GenerationResult) -> float | None:
    """
    :param result: A generation
    :return: The champion's held-out trial mean minus the injected actor's in the generation's duel, where the champion
        played at least as many trial episodes (None: no such comparison)
    """
    if result.duel_injected_mean is None or result.duel_champion_episodes < result.duel_injected_episodes:
        return None
    return result.duel_champion_mean - result.duel_injected_mean


def lead_noise(result: GenerationResult) -> float:
    """
    :param result: A generation whose duel compared the champion and the injected actor (:func:`champion_lead`)
    :return: The standard error of the lead, from the two trials' pooled variance (``inf`` on two episodes or fewer)
    """
    n_champion, n_injected = result.duel_champion_episodes, result.duel_injected_episodes
    if n_champion + n_injected <= 2:
        return math.inf
    squares = n_champion * result.duel_champion_std**2 + n_injected * result.duel_injected_std**2
    return math.sqrt(squares / (n_champion + n_injected - 2) * (1 / n_champion + 1 / n_injected))


@dataclass(frozen=True)
class BridgeSettings:
    """The settings the bridges read, as the model holds them when ``learn`` starts (XTD3's docstring: meaning, range)."""

    learning_starts: int
    batch_size: int
    learning_rate: Any
    gamma: float
    guided_fraction: float
    guided_steps: int
    guided_steps_per_step: float
    guided_learning_rate: float
    guided_patience: int
    prescreen_candidates: int
    elite_pull: float
    pull_target: str
    pull_margin: float
    copy_margin: float | None
    fitness_horizon: int | None

    @classmethod
    def from_args(cls, args: Mapping[str, Any]) -> "BridgeSettings":
        """:param args: The settings by name (``vars(model)``, once ``check_xtd3_args`` passed them)"""
        return cls(**{field.name: args[field.name] for field in fields(cls)})


class LearnerBridge:
    """
    The learner's side of the bridges (``model.bridge``): its injection, the offspring it guides and screens, the pull
    toward ``pull_target`` and the hard copy of the champion. XTD3 builds one at setup and at every ``learn``.

    :param networks: The learner's policy: its ``actor``, ``actor_target`` and ``critic``
    :param search: The genetic search the learner crosses to
    :param memory: The learner's replay buffer
    :param vec_normalize_env: The learner's ``VecNormalize``, if any (replay states are normalized as it sees them)
    :param settings: The bridges' settings
    :param logger: Where the bridges' decisions are logged
    """

    def __init__(
        self,
        *,
        networks: TD3Policy,
        search: GeneticSearch,
        memory: SplitReplayBuffer,
        vec_normalize_env: VecNormalize | None,
        settings: BridgeSettings,
        logger: Logger,
    ) -> None:
        self.actor, self.actor_target, self.critic = networks.actor, networks.actor_target, networks.critic
        self.search = search
        self.memory = memory
        self.vec_normalize_env = vec_normalize_env
        self.settings = settings
        self.logger = logger

    @property
    def collects(self) -> bool:
        """Whether evaluations keep their transitions: only for a genetic memory."""
        return self.memory.genetic is not None

    def learning_started(self, num_timesteps: int) -> bool:
        """:return: Whether ``learning_starts`` steps have passed (the critic guides and screens only then)"""
        return num_timesteps >= self.settings.learning_starts

    def diverged(self) -> list[str]:
        """:return: Which of the learner's actor and critic hold a NaN or infinite parameter (none: it may cross)"""
        return non_finite_networks(actor=self.actor, critic=self.critic)

    def deployed_until_crowned(self) -> str:
        """:return: What ``model.champion`` gives until a champion is crowned: the learner's actor, or (diverged) an error"""
        if "actor" in self.diverged():
            return "raises until one is: the learner's actor holds NaN or infinite parameters"
        return "is the learner's actor until one is crowned"

    def may_cross(self) -> bool:
        """:return: Whether the learner may cross to the population now (its networks are finite), logged and warned"""
        diverged = self.diverged()
        self.logger.record("ga/learner_non_finite", int(bool(diverged)))
        if diverged:
            warn(
                f"The learner's {' and '.join(diverged)} hold NaN or infinite parameters: its training diverged. It is "
                "no longer injected into the population, guides and screens no offspring and plays no final challenge; "
                "the population goes on as a GA's (ga/learner_non_finite is 1). Lower learning_rate "
                f"({self.settings.learning_rate}) or scale the rewards (VecNormalize(norm_reward=True))",
                RuntimeWarning,
            )
        return not diverged

    def injected(self, may_cross: bool) -> th.Tensor | None:
        """
        :param may_cross: What :meth:`may_cross` said
        :return: The learner's actor as a row of the population (None: it may not cross)
        """
        return actor_to_vector(self.actor) if may_cross else None

    def sample_observations(self) -> th.Tensor:
        """:return: A batch of ``batch_size`` replay states, normalized as the learner sees them"""
        return self.memory.sample(self.settings.batch_size, env=self.vec_normalize_env).observations

    def guided_steps(self, generation_steps: int) -> int:
        """
        :param generation_steps: The env steps of the last generation
        :return: Each guided offspring's gradient steps: ``guided_steps`` plus ``guided_steps_per_step`` per such step
        """
        settings = self.settings
        return settings.guided_steps + round(settings.guided_steps_per_step * generation_steps)

    def train_on_critic(self, rows: th.Tensor, n_steps: int | None = None) -> th.Tensor:
        """
        :param rows: Flat parameters of offspring
        :param n_steps: Actor-gradient steps each (None: ``guided_steps``)
        :return: ``rows`` after their steps on the learner's first critic
        """
        settings = self.settings
        n_steps = settings.guided_steps if n_steps is None else n_steps
        return train_on_critic(rows, self.actor, self.critic, self.sample_observations, n_steps, settings.guided_learning_rate)

    def guide(self, may_cross: bool, num_timesteps: int, generation_steps: int) -> None:
        """
        Train ``guided_fraction`` of the search's offspring on the learner's critic, logged as ``ga/guided``.

        :param may_cross: What :meth:`may_cross` said
        :param num_timesteps: The env steps so far
        :param generation_steps: The env steps of the last generation
        """
        settings = self.settings
        if not (may_cross and settings.guided_fraction > 0 and self.learning_started(num_timesteps)):
            return
        n_steps = self.guided_steps(generation_steps)

        def train(rows: th.Tensor) -> th.Tensor:
            return self.train_on_critic(rows, n_steps)

        guided, non_finite = self.search.guide_offspring(train, settings.guided_fraction, patience=settings.guided_patience)
        self.logger.record("ga/guided", len(guided))
        self.logger.record("ga/guided_steps", n_steps)
        self.logger.record("ga/guided_non_finite", len(non_finite))
        if non_finite:
            warn(
                "Guided offspring came out of their actor-gradient steps on the learner's critic with non-finite "
                "parameters: they are evaluated as crossover and mutation made them, not marked guided, and "
                f"counted as ga/guided_non_finite. Lower guided_learning_rate ({settings.guided_learning_rate}) or "
                f"guided_steps ({n_steps}), or look for non-finite values in the learner's critic",
                RuntimeWarning,
            )

    def screen(self, may_cross: bool, num_timesteps: int) -> dict[str, Any]:
        """
        :param may_cross: Whether the learner may cross now
        :param num_timesteps: The env steps so far
        :return: The arguments of a generation's pre-screening by the learner's first critic (none: not screened),
            logged as ``ga/prescreened``
        """
        settings = self.settings
        screened = settings.prescreen_candidates > 1 and self.learning_started(num_timesteps) and may_cross
        self.logger.record("ga/prescreened", int(screened))
        if not screened:
            return {}
        observations = self.sample_observations()

        def score(children: th.Tensor) -> th.Tensor:
            return score_on_critic(children, self.actor, self.critic, observations)

        return dict(n_candidates=settings.prescreen_candidates, score=score)

    def fitness_horizon(self, may_cross: bool, num_timesteps: int) -> dict[str, Any]:
        """
        :param may_cross: Whether the learner may cross now
        :param num_timesteps: The env steps so far
        :return: ``fitness_horizon`` and the critic's value of the episodes it cuts, once the critic trains (none:
            whole episodes)
        """
        horizon = self.settings.fitness_horizon
        if horizon is None or not (may_cross and self.learning_started(num_timesteps)):
            return {}
        return dict(horizon=horizon, value=critic_value(self.actor, self.critic, self.settings.gamma, self.vec_normalize_env))

    def after_generation(self, result: GenerationResult) -> None:
        """
        The learner's side of a generation: the comparisons logged, then the hard copy or else the pull.

        :param result: The generation
        """
        logger = self.logger
        if result.injected_index is not None:
            for key, rule in (("", beaten_by_champion), ("_by_elite", beaten_by_elite), ("_in_duel", beaten_in_duel)):
                logger.record(f"ga/injected_beaten{key}", int(rule(result)))
        lead = champion_lead(result)
        if lead is not None:
            logger.record("ga/copy_lead", lead)
            logger.record("ga/lead_noise", lead_noise(result))
        copied = self.copy_champion(result)
        logger.record("ga/pulled", int(not copied and self.pull(result)))

    def beyond_noise(self, result: GenerationResult) -> bool:
        """
        :param result: A generation
        :return: Whether the champion's lead in the duel is more than ``pull_margin`` standard errors (true for a
            margin of 0, which asks for no duel)
        """
        margin = self.settings.pull_margin
        if margin == 0:
            return True
        lead = champion_lead(result)
        return lead is not None and lead > margin * lead_noise(result)

    def pull(self, result: GenerationResult) -> bool:
        """
        :param result: The generation
        :return: Whether the learner's actor moved ``elite_pull`` of the way toward ``pull_target``, which beat it
            (by more than ``pull_margin`` standard errors in the duel)
        """
        settings = self.settings
        pulled = settings.elite_pull > 0 and PULL_RULES[settings.pull_target](result) and self.beyond_noise(result)
        if pulled:
            target = result.population[0] if settings.pull_target == "elite" else self.search.champion.params
            pull_toward(self.actor, target, settings.elite_pull)
        return pulled

    def copy_champion(self, result: GenerationResult) -> bool:
        """
        With ``copy_margin``: the learner's actor and actor target take the champion's parameters, and the actor's
        optimizer starts again, when the champion led the injected actor in the generation's duel
        (:func:`champion_lead`) by more than the margin and by more than ``pull_margin`` standard errors. Logged as
        ``ga/copied``.

        :param result: The generation
        :return: Whether it copied
        """
        lead = champion_lead(result)
        margin = self.settings.copy_margin
        copied = margin is not None and lead is not None and lead > margin and self.beyond_noise(result)
        if copied:
            for actor in (self.actor, self.actor_target):
                vector_to_actor(self.search.champion.params, actor)
            self.actor.optimizer.state.clear()  # a fresh Adam state
        self.logger.record("ga/copied", int(copied))
        return copied
