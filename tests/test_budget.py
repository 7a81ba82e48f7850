"""learn(T) spends T environment steps: it ends within 5% of T and never past it, for GA and XDDPG, whatever the env."""

import signal
from contextlib import contextmanager

import pytest
from conftest import tiny_kwargs
from gymnasium.envs.classic_control import PendulumEnv

from sb3_xddpg import GA, XDDPG


@contextmanager
def time_limit(seconds: int):
    """Fail, rather than hang, if the block runs longer than ``seconds``."""

    def fail(*_):
        raise TimeoutError(f"learn() did not return within {seconds} s")

    previous = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize(
    "model_class, env_id, budgets",
    [
        # A GA generation costs 800-1,400 steps on Pendulum (4 individuals and 2-3 held-out episodes of 200 steps).
        (GA, "Pendulum-v1", (1_500, 2_000, 3_100)),
        # XDDPG's first generation comes after 200 explorer steps and costs more than the steps left at 600 and 1,500.
        (XDDPG, "Pendulum-v1", (600, 1_500, 3_100)),
        (GA, "LunarLanderContinuous-v3", (3_000, 5_000)),
        (XDDPG, "LunarLanderContinuous-v3", (1_200, 3_000)),
    ],
)
def test_learn_ends_within_five_percent_of_its_budget(model_class, env_id, budgets):
    for budget in budgets:
        model = model_class("MlpPolicy", env_id, **tiny_kwargs(model_class))
        model.learn(budget)
        assert 0.95 * budget <= model.num_timesteps <= budget, (budget, model.num_timesteps, model.generation)
        if model_class is XDDPG:
            assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps


def test_the_first_xddpg_generation_is_skipped_when_its_expected_cost_does_not_fit():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    model.learn(600)
    # At 200 explorer steps, one 200-step episode was seen: a generation of 4 + 2 episodes is expected to cost
    # 1,200 steps, more than the 400 left, so none runs; the agent's challenge and the explorers take them.
    assert model.generation == 0 and model.num_timesteps == 600
    assert model.eval_timesteps == model.held_out_timesteps == sum(r.n_steps for r in model.final_challenge.held_out)


@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_learn_returns_within_its_budget_on_an_env_whose_episodes_never_end(model_class):
    # PendulumEnv built directly has no TimeLimit: its episodes never end.
    model = model_class("MlpPolicy", PendulumEnv(), **tiny_kwargs(model_class))
    with time_limit(120), pytest.warns(UserWarning, match="TimeLimit"):
        model.learn(3_000)
    assert model.num_timesteps <= 3_000
    assert model.generation >= 1 and model.last_generation.cut_by_budget
    assert model.champion_generation == -1  # no cut episode counted as a finished one
