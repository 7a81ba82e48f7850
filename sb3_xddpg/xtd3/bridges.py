"""
The bridges between X-DDPG's learner and the population: :class:`LearnerBridge`, the learner's side, and the
operations on networks it uses (see the user guide's "What happens in a generation").
"""

import copy
from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.checks import PULL_TARGETS
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor
from sb3_xddpg.common.results import GenerationResult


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


class LearnerBridge:
    """
    The learner's side of the bridges (``model.bridge``): its injection, the offspring it guides and screens, the pull
    toward ``pull_target`` and the hard copy of the champion; the settings are read from the model at each call.

    :param model: The X-DDPG model whose learner crosses
    """

    def __init__(self, model: Any) -> None:  # an XTD3: imported here, xtd3.py would import itself back
        self.model = model

    @property
    def collects(self) -> bool:
        """Whether evaluations keep their transitions: only for a genetic memory."""
        return self.model.replay_buffer.genetic is not None

    @property
    def learning_started(self) -> bool:
        """Whether ``learning_starts`` steps have passed (the critic guides and screens only then)."""
        return self.model.num_timesteps >= self.model.learning_starts

    def diverged(self) -> list[str]:
        """:return: Which of the learner's actor and critic hold a NaN or infinite parameter (none: it may cross)"""
        return non_finite_networks(actor=self.model.actor, critic=self.model.critic)

    def may_cross(self) -> bool:
        """:return: Whether the learner may cross to the population now (its networks are finite), logged and warned"""
        diverged = self.diverged()
        self.model.logger.record("ga/learner_non_finite", int(bool(diverged)))
        if diverged:
            warn(
                f"The learner's {' and '.join(diverged)} hold NaN or infinite parameters: its training diverged. It is "
                "no longer injected into the population, guides and screens no offspring and plays no final challenge; "
                "the population goes on as a GA's (ga/learner_non_finite is 1). Lower learning_rate "
                f"({self.model.learning_rate}) or scale the rewards (VecNormalize(norm_reward=True))",
                RuntimeWarning,
            )
        return not diverged

    def injected(self, may_cross: bool) -> th.Tensor | None:
        """
        :param may_cross: What :meth:`may_cross` said
        :return: The learner's actor as a row of the population (None: it may not cross)
        """
        return actor_to_vector(self.model.actor) if may_cross else None

    def replay_observations(self) -> th.Tensor:
        """:return: A batch of ``batch_size`` replay states, normalized as the learner sees them"""
        model = self.model
        return model.replay_buffer.sample(model.batch_size, env=model._vec_normalize_env).observations

    def train_on_critic(self, rows: th.Tensor) -> th.Tensor:
        """
        :param rows: Flat parameters of offspring
        :return: ``rows`` after ``guided_steps`` actor-gradient steps each on the learner's first critic
        """
        model = self.model
        return train_on_critic(
            rows, model.actor, model.critic, self.replay_observations, model.guided_steps, model.guided_learning_rate
        )

    def guide(self, may_cross: bool) -> None:
        """
        Train ``guided_fraction`` of the search's offspring on the learner's critic, logged as ``ga/guided``.

        :param may_cross: What :meth:`may_cross` said
        """
        model = self.model
        if not (may_cross and model.guided_fraction > 0 and self.learning_started):
            return
        guided, non_finite = model.search.guide_offspring(
            self.train_on_critic, model.guided_fraction, patience=model.guided_patience
        )
        model.logger.record("ga/guided", len(guided))
        model.logger.record("ga/guided_non_finite", len(non_finite))
        if non_finite:
            warn(
                "Guided offspring came out of their actor-gradient steps on the learner's critic with non-finite "
                "parameters: they are evaluated as crossover and mutation made them, not marked guided, and "
                f"counted as ga/guided_non_finite. Lower guided_learning_rate ({model.guided_learning_rate}) or "
                f"guided_steps ({model.guided_steps}), or look for non-finite values in the learner's critic",
                RuntimeWarning,
            )

    def screen(self, may_cross: bool) -> dict[str, Any]:
        """
        :param may_cross: Whether the learner may cross now
        :return: The arguments of a generation's pre-screening by the learner's first critic (none: not screened),
            logged as ``ga/prescreened``
        """
        model = self.model
        screened = model.prescreen_candidates > 1 and self.learning_started and may_cross
        model.logger.record("ga/prescreened", int(screened))
        if not screened:
            return {}
        observations = self.replay_observations()

        def score(children: th.Tensor) -> th.Tensor:
            return score_on_critic(children, model.actor, model.critic, observations)

        return dict(n_candidates=model.prescreen_candidates, score=score)

    def after_generation(self, result: GenerationResult) -> None:
        """
        The learner's side of a generation: the comparisons logged, then the hard copy or else the pull.

        :param result: The generation
        """
        logger = self.model.logger
        if result.injected_index is not None:
            for key, rule in (("", beaten_by_champion), ("_by_elite", beaten_by_elite), ("_in_duel", beaten_in_duel)):
                logger.record(f"ga/injected_beaten{key}", int(rule(result)))
        copied = self.copy_champion(result)
        logger.record("ga/pulled", int(not copied and self.pull(result)))

    def pull(self, result: GenerationResult) -> bool:
        """
        :param result: The generation
        :return: Whether the learner's actor moved ``elite_pull`` of the way toward ``pull_target``, which beat it
        :raises ValueError: for a ``pull_target`` no rule knows
        """
        model = self.model
        rule = PULL_RULES.get(model.pull_target)
        if rule is None:  # learn checks it first (check_xtd3_args): no unknown value is taken for a known one
            raise ValueError(f"pull_target must be one of {PULL_TARGETS}, got {model.pull_target!r}")
        pulled = model.elite_pull > 0 and rule(result)
        if pulled:
            target = result.population[0] if model.pull_target == "elite" else model.search.champion.params
            pull_toward(model.actor, target, model.elite_pull)
        return pulled

    def copy_champion(self, result: GenerationResult) -> bool:
        """
        With ``copy_margin``: the learner's actor and actor target take the champion's parameters, and the actor's
        optimizer starts again, when the champion led the injected actor by more than the margin in the generation's
        duel (:func:`champion_lead`). Logged as ``ga/copied`` and ``ga/copy_lead``.

        :param result: The generation
        :return: Whether it copied
        """
        model = self.model
        lead = champion_lead(result)
        if lead is not None:
            model.logger.record("ga/copy_lead", lead)
        copied = model.copy_margin is not None and lead is not None and lead > model.copy_margin
        if copied:
            for actor in (model.actor, model.actor_target):
                vector_to_actor(model.search.champion.params, actor)
            model.actor.optimizer.state.clear()  # a fresh Adam state
        model.logger.record("ga/copied", int(copied))
        return copied
