"""DDPG as TD3's special case, as SB3 makes it: what AEDDPG and XDDPG fix, and whether a saved model's learner was DDPG's."""

from collections.abc import Mapping
from typing import Any, TypedDict


class TD3Settings(TypedDict):
    """TD3's own constructor arguments, beside ``n_critics`` (a policy argument)."""

    policy_delay: int
    target_policy_noise: float
    target_noise_clip: float


DDPG_SETTINGS: TD3Settings = {"policy_delay": 1, "target_policy_noise": 0.1, "target_noise_clip": 0.0}
"""What SB3's ``DDPG`` passes to ``TD3.__init__``: the actor updated at every critic update, and the target policy's
smoothing noise clipped to nothing (its scale must still be positive for TD3)."""


def with_one_critic(policy_kwargs: dict[str, Any]) -> None:
    """:param policy_kwargs: The model's ``policy_kwargs``, given ``n_critics=1`` (SB3's DDPG) unless the user gave one"""
    if "n_critics" not in policy_kwargs:
        policy_kwargs["n_critics"] = 1


def has_ddpg_learner(data: Mapping[str, Any]) -> bool:
    """
    :param data: The data of a zip saved by SB3's ``save`` (a TD3 or DDPG, or a subclass)
    :return: Whether its learner is DDPG's: no policy delay, no target smoothing and one critic
    """
    policy_kwargs = data.get("policy_kwargs") or {}
    return (
        data.get("policy_delay") == DDPG_SETTINGS["policy_delay"]
        and data.get("target_noise_clip") == DDPG_SETTINGS["target_noise_clip"]
        and policy_kwargs.get("n_critics", 2) == 1  # TD3Policy's default: two critics
    )
