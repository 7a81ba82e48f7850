"""
The bridges from the population back to X-DDPG's learner, as operations on networks: offspring trained on the
learner's critic (CEM-RL) or screened by it (PGPS), and the learner's actor pulled toward the elite (Supe-RL); and
the test a learner passes before it crosses any of them.
"""

import copy
from collections.abc import Callable

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.population import actor_to_vector, vector_to_actor


def non_finite_networks(**networks: th.nn.Module) -> list[str]:
    """
    :param networks: Networks by name (the learner's ``actor`` and ``critic``)
    :return: The names of those with a NaN or infinite parameter, in the order given (a learner whose training
        diverged: Adam keeps a non-finite parameter non-finite, and its actor acts NaN)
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
    Each row, loaded into a copy of ``actor``, takes ``n_steps`` gradient steps that raise ``critic``'s first Q on
    the states ``sample_observations`` gives, with an Adam optimizer of its own; ``critic`` does not change.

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
    :return: Each row's mean first Q over ``observations``, ``(k,)`` float64 on the CPU (a score that is not finite
        ranks below every other in :func:`~sb3_xddpg.common.genetic.screen_offspring`)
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
