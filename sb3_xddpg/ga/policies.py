import inspect
from collections.abc import Mapping
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, FlattenExtractor, NatureCNN
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.td3.policies import Actor
from torch import nn

#: Why a GA policy takes none of the policy arguments of SB3's DDPG / TD3 that are not its own (X-DDPG's ``policy_kwargs``
#: hold them).
_NOT_A_GA_POLICY_ARGUMENT = {
    "n_critics": "a GA has no critic (it is the learner's argument of XDDPG, XTD3 and SB3's DDPG / TD3)",
    "share_features_extractor": "a GA has no critic to share the actor's features extractor with",
    "optimizer_class": "a GA takes no gradient steps, so it has no optimizer",
    "optimizer_kwargs": "a GA takes no gradient steps, so it has no optimizer",
}


def check_policy_kwargs(policy_class: type[BasePolicy], policy_kwargs: Mapping[str, Any]) -> None:
    """
    Refuse, before the policy is built, a ``policy_kwargs`` key that the policy's constructor does not take.

    :param policy_class: The GA's policy class (a :class:`GAPolicy` or a subclass)
    :param policy_kwargs: The ``policy_kwargs`` the GA was given
    :raises ValueError: naming ``policy_kwargs['key']``, why a GA policy does not take it and the keys it takes
    """
    parameters = inspect.signature(policy_class.__init__).parameters
    if any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in parameters.values()):
        return
    positional = ("self", "observation_space", "action_space", "lr_schedule")  # SB3 passes them, not policy_kwargs
    allowed = [name for name in parameters if name not in positional]
    for key in policy_kwargs:
        if key in allowed:
            continue
        reason = _NOT_A_GA_POLICY_ARGUMENT.get(key, f"{policy_class.__name__} has no such argument")
        raise ValueError(
            f"policy_kwargs[{key!r}] is not an argument of the GA's policy: {reason}. "
            f"{policy_class.__name__} takes {', '.join(allowed)}; remove {key!r} from policy_kwargs"
        )


class GAPolicy(BasePolicy):
    """
    Policy of the GA: one deterministic actor of DDPG's architecture (SB3's TD3 ``Actor``), which holds the champion.

    :param observation_space: Observation space
    :param action_space: Action space (Box)
    :param lr_schedule: Unused (the GA takes no gradient steps); accepted for SB3's policy interface
    :param net_arch: Hidden layer sizes of the actor; None means DDPG's [400, 300]
    :param activation_fn: Activation function
    :param features_extractor_class: Features extractor to use (None: the class's default, ``FlattenExtractor`` here)
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    """

    actor: Actor
    #: The features extractor when none is given (SB3's choice for the same kind of policy).
    default_features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Any = None,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class or self.default_features_extractor_class,
            features_extractor_kwargs,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.net_arch = [400, 300] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.actor = self.make_actor()

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
            )
        )
        return data

    def make_actor(self) -> Actor:
        """:return: A new actor of the policy's architecture, freshly initialised."""
        features_extractor = self.make_features_extractor()
        assert isinstance(self.action_space, spaces.Box)  # checked by the GA
        return Actor(
            self.observation_space,
            self.action_space,
            net_arch=self.net_arch,
            features_extractor=features_extractor,
            features_dim=features_extractor.features_dim,
            activation_fn=self.activation_fn,
            normalize_images=self.normalize_images,
        ).to(self.device)

    def forward(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(observation, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self.actor(observation)


MlpPolicy = GAPolicy


class CnnPolicy(GAPolicy):
    """:class:`GAPolicy` for image observations: a ``NatureCNN`` features extractor by default, as SB3's TD3's."""

    default_features_extractor_class = NatureCNN


class MultiInputPolicy(GAPolicy):
    """:class:`GAPolicy` for Dict observations: a ``CombinedExtractor`` by default, as SB3's TD3's."""

    default_features_extractor_class = CombinedExtractor
