"""
X-DDPG's cheaper fitness (``fitness_horizon``, ERL-Re2's): an evaluation episode cut after ``H`` steps is finished by
the learner's critic, its value the ``H`` rewards plus ``gamma ** H * Q1(s_H, pi(s_H))`` (the user guide's "What happens
in a generation").
"""

import copy
from functools import partial
from typing import cast

import numpy as np
import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.observations import Observations, index_observations
from sb3_xddpg.common.population import vector_to_actor
from sb3_xddpg.common.search import BootstrapValue


def bootstrap_values(
    rows: th.Tensor,
    observations: Observations,
    steps: np.ndarray,
    actor: Actor,
    critic: ContinuousCritic,
    gamma: float,
    vec_normalize: VecNormalize | None = None,
) -> np.ndarray:
    """
    ``gamma ** steps * Q1(s, pi(s))`` of each row's state, with each row's own actor; ``actor`` and ``critic`` unchanged.

    :param rows: Flat parameters of the actors, ``(k, n_params)`` (a row may repeat: it acts once on all its states)
    :param observations: Their states, one per row, unnormalized (as the rollout recorded them)
    :param steps: The steps from each episode's start to its state, ``(k,)``
    :param actor: An actor of their architecture (the learner's: its device is theirs while they act)
    :param critic: The critic whose ``q1_forward`` values them (the learner's first)
    :param gamma: The learner's discount factor
    :param vec_normalize: The learner's ``VecNormalize``, whose statistics normalize the states as its replay does
    :return: The discounted values, ``(k,)`` float64
    """
    if vec_normalize is not None:
        observations = vec_normalize.normalize_obs(observations)
    states = obs_as_tensor(observations, critic.device)
    player = copy.deepcopy(actor)
    unique, inverse = th.unique(rows.detach().to("cpu", th.float32), dim=0, return_inverse=True)
    with th.no_grad():
        actions = th.empty((len(rows), get_action_dim(actor.action_space)), device=critic.device)
        for index, row in enumerate(unique):
            mine = (inverse == index).to(critic.device)
            vector_to_actor(row, player)
            actions[mine] = player(index_observations(states, mine))
        # SB3 types q1_forward's observations as a tensor; a Dict space's critic takes a dict of them.
        q_values = critic.q1_forward(cast(th.Tensor, states), actions).reshape(-1).double().cpu().numpy()
    return gamma ** np.asarray(steps, dtype=np.float64) * q_values


def critic_value(
    actor: Actor, critic: ContinuousCritic, gamma: float, vec_normalize: VecNormalize | None = None
) -> BootstrapValue:
    """:return: :func:`bootstrap_values` of these networks, the search's ``value`` (its parameters are that function's)"""
    return partial(bootstrap_values, actor=actor, critic=critic, gamma=gamma, vec_normalize=vec_normalize)
