"""The TD3 versions (AETD3, XTD3) and their DDPG special cases (AEDDPG, XDDPG), as SB3's TD3 and DDPG."""

import inspect

import pytest
import torch as th
from conftest import tiny_kwargs
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.envs import IdentityEnvBox

from sb3_xddpg import AEDDPG, AETD3, XDDPG, XTD3

TD3_SETTINGS = ("policy_delay", "target_policy_noise", "target_noise_clip")
TD3_ARGUMENTS = (*TD3_SETTINGS, "stats_window_size")  # what SB3's TD3 takes and its DDPG does not
SPECIAL_CASES = [(AEDDPG, AETD3), (XDDPG, XTD3)]


def parameters(cls):
    return inspect.signature(cls).parameters


@pytest.mark.parametrize(("ddpg_class", "td3_class"), SPECIAL_CASES)
def test_the_ddpg_classes_are_their_td3_versions_with_ddpgs_settings(ddpg_class, td3_class):
    # As SB3's DDPG of TD3: a subclass (and still a DDPG) whose constructor takes TD3's arguments but its own.
    assert issubclass(ddpg_class, td3_class) and issubclass(ddpg_class, DDPG) and not issubclass(td3_class, DDPG)
    assert {name for name in vars(ddpg_class) if not name.startswith("_")} == {"learn"}  # and __init__: no other body
    assert "__init__" in vars(ddpg_class)
    td3_parameters = parameters(td3_class)
    for name in TD3_ARGUMENTS:
        assert td3_parameters[name].default == parameters(TD3)[name].default, name
    kept = [(name, p.default) for name, p in td3_parameters.items() if name not in TD3_ARGUMENTS]
    assert [(name, p.default) for name, p in parameters(ddpg_class).items()] == kept
    # The learners they build: TD3's defaults and two critics, DDPG's fixed settings and one critic unless given.
    kwargs = dict(policy_kwargs=dict(net_arch=[8]), buffer_size=100, episodic_buffer_size=10)
    td3 = td3_class("MlpPolicy", "Pendulum-v1", **kwargs)
    assert (td3.policy_delay, td3.target_policy_noise, td3.target_noise_clip) == (2, 0.2, 0.5)
    assert len(td3.critic.q_networks) == 2
    ddpg = ddpg_class("MlpPolicy", "Pendulum-v1", **kwargs)
    reference = DDPG("MlpPolicy", "Pendulum-v1", buffer_size=100)
    assert {name: getattr(ddpg, name) for name in TD3_SETTINGS} == {name: getattr(reference, name) for name in TD3_SETTINGS}
    assert len(ddpg.critic.q_networks) == 1
    two = ddpg_class("MlpPolicy", "Pendulum-v1", **dict(kwargs, policy_kwargs=dict(net_arch=[8], n_critics=2)))
    assert len(two.critic.q_networks) == 2  # SB3's DDPG keeps a given n_critics too
    given = dict(policy_delay=3, target_policy_noise=0.4, target_noise_clip=0.1)
    td3 = td3_class("MlpPolicy", "Pendulum-v1", **kwargs, **given, stats_window_size=7)
    assert {name: getattr(td3, name) for name in given} == given and td3._stats_window_size == 7


# 20-step episodes: a generation of the tiny settings costs 4 + 2 episodes, 120 steps.
SHORT = dict(generation_freq=100, learning_starts=100, genetic_updates_per_step=0.5)


@pytest.mark.slow
def test_an_xtd3_with_ddpgs_settings_is_an_xddpg():
    # Same seed, same steps: DDPG's settings given to XTD3 make the same model as XDDPG, bit for bit.
    ddpg_settings = dict(policy_delay=1, target_policy_noise=0.1, target_noise_clip=0.0)
    models = []
    for model_class, extra in ((XDDPG, {}), (XTD3, ddpg_settings)):
        kwargs = tiny_kwargs(model_class, **SHORT, **extra)
        kwargs["policy_kwargs"] = dict(kwargs["policy_kwargs"], n_critics=1)
        models.append(model_class("MlpPolicy", IdentityEnvBox(ep_length=20), **kwargs).learn(800))
    xddpg, xtd3 = models
    assert xddpg.generation == xtd3.generation >= 1 and xddpg._n_updates == xtd3._n_updates > 0
    for name in ("actor", "critic", "actor_target", "critic_target"):
        ours, theirs = getattr(xddpg, name).state_dict(), getattr(xtd3, name).state_dict()
        assert all(th.equal(ours[key], theirs[key]) for key in ours), name
    assert th.equal(xddpg.population, xtd3.population) and th.equal(xddpg.champion_params, xtd3.champion_params)


def counted_steps(optimizer):
    """Count ``optimizer``'s steps: :return: a list whose length is the number of steps taken so far"""
    steps = []
    step = optimizer.step

    def counting(*args, **kwargs):
        steps.append(1)
        return step(*args, **kwargs)

    optimizer.step = counting
    return steps


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_class", "steps", "overrides"),
    [(AETD3, 300, {}), (XTD3, 800, SHORT), (AEDDPG, 300, {})],
    ids=["AETD3", "XTD3", "AEDDPG"],
)
def test_the_actor_is_updated_once_every_policy_delay_critic_updates(model_class, steps, overrides):
    model = model_class("MlpPolicy", IdentityEnvBox(ep_length=20), **tiny_kwargs(model_class, **overrides))
    critic_steps, actor_steps = counted_steps(model.critic.optimizer), counted_steps(model.actor.optimizer)
    model.learn(steps)
    delay = 1 if model_class is AEDDPG else 2  # TD3's default, or DDPG's
    assert model.policy_delay == delay
    # Every gradient step, explorers' and generations' alike, updates the critic; one in policy_delay the actor.
    assert len(critic_steps) == model._n_updates > 100
    assert len(actor_steps) == model._n_updates // delay
    if model_class is XTD3:
        assert model.generation >= 1 and 0 < model.genetic_updates < model._n_updates
