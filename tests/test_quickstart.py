"""The README's first command, ``python -m sb3_xddpg.quickstart``: its options and its errors (the training itself is
what the README measures, too long for a test)."""

import warnings

import pytest
import torch as th
from stable_baselines3.common.save_util import open_path

from sb3_xddpg import quickstart


def quickstart_error(argv, capsys) -> str:
    """:return: What the quickstart prints when it refuses ``argv`` as argparse does (exit status 2)"""
    with pytest.raises(SystemExit) as exit_:
        quickstart.main(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def test_an_unknown_env_id_is_refused_naming_env(capsys):
    error = quickstart_error(["--env", "NoSuchEnv-v0"], capsys)
    assert "error: --env 'NoSuchEnv-v0' is not an env this Gymnasium can make" in error
    assert "allowed: the id of a registered Gymnasium env with a Box (continuous) action space, such as Pendulum-v1" in error


def test_an_env_with_discrete_actions_is_refused_naming_env(capsys):
    error = quickstart_error(["--env", "CartPole-v1"], capsys)
    assert "error: --env 'CartPole-v1' has the action space Discrete(2): X-DDPG needs a Box (continuous) action space" in error


def test_a_seed_numpy_cannot_take_is_refused_naming_seed(capsys):
    assert "error: --seed must be an integer in [0, 2**32 - 1]" in quickstart_error(["--seed", "-1"], capsys)


def test_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit) as exit_:
        quickstart.main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help texts
    for default in ("(default: Pendulum-v1)", "(default: 20000)", "(default: 0)", "(default: xddpg_quickstart)"):
        assert default in text


def test_the_quickstart_runs_on_one_torch_thread():
    # Two threads contending for the one core a second process leaves free made the default run 6 times slower.
    th.set_num_threads(2)
    with pytest.raises(SystemExit):
        quickstart.main(["--help"])
    assert th.get_num_threads() == 1


@pytest.mark.parametrize(("name", "file"), [("model", "model.zip"), ("model.zip", "model.zip"), ("run.v2", "run.v2")])
def test_the_printed_save_path_is_the_file_sb3_writes(tmp_path, name, file):
    path = quickstart.save_path(str(tmp_path / name))
    open_path(path, "w", suffix="zip").close()  # what SB3's save opens
    assert path == tmp_path / file and [p.name for p in tmp_path.iterdir()] == [file]


def test_the_usage_line_is_the_command_that_runs_the_quickstart(capsys):
    # It said "usage: quickstart.py", a file the user never ran.
    assert quickstart_error(["--seed", "-1"], capsys).startswith("usage: python -m sb3_xddpg.quickstart [-h]")


def test_a_budget_below_what_the_budget_rule_needs_for_a_champion_is_refused_naming_timesteps(capsys):
    # The floor was generation_freq (5000): a generation of the defaults on Pendulum costs 19 episodes of 200 steps more,
    # and the final challenge's reserve (its smallest trial, 4 episodes) 800 beside it.
    error = quickstart_error(["--timesteps", "9599"], capsys)
    assert "error: --timesteps must be at least 9600 on Pendulum-v1: generation_freq=5000 explorer steps" in error


# 1.0: the final challenge keeps steps aside at the floor; a share waits for learning_starts
@pytest.mark.parametrize(("champion_budget", "ga_share_bounds"), [(0.1, None), (1.0, None), (0.1, (0.1, 0.5))])
def test_the_floor_is_the_smallest_budget_whose_first_generation_runs(champion_budget, ga_share_bounds):
    import gymnasium as gym
    from conftest import tiny_kwargs

    from sb3_xddpg import XDDPG

    def model():
        kwargs = tiny_kwargs(XDDPG, evaluator="in_process", champion_budget=champion_budget)
        kwargs.update(ga_share_bounds=ga_share_bounds)
        return XDDPG("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=20), **kwargs)

    floor = quickstart.minimum_timesteps(model())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # crowned no champion, or only the learner's actor in the final challenge
        assert model().learn(floor - 1).generation == 0
    at_floor = model().learn(floor)
    assert at_floor.generation >= 1 and not at_floor.search.last_generation.cut_by_budget
    assert at_floor.champion_state.crowned  # by it (or by the final challenge after it, which its reserve holds)
