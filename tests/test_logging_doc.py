"""Every key the algorithms log is in docs/guide/logging.md: a key added to the code fails here until it is documented."""

import re
from pathlib import Path

import gymnasium as gym
import pytest
from conftest import capture_logs, tiny_kwargs

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm

LOGGING_PAGE = Path(__file__).resolve().parent.parent / "docs" / "guide" / "logging.md"


def documented_keys() -> set[str]:
    """:return: Every logger key (``prefix/name``) the page names in backticks"""
    return set(re.findall(r"`([a-z_]+/[a-z0-9_]+)`", LOGGING_PAGE.read_text()))


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG, XTD3, AEDDPG, AETD3])
def test_every_logged_key_is_documented(model_class):
    env = gym.make("Pendulum-v1", max_episode_steps=50)
    # The bridges on (the defaults) and 100 steps between generations: every generation key, the guided rows' included.
    kwargs = tiny_kwargs(model_class, generation_freq=100) if issubclass(model_class, XTD3) else tiny_kwargs(model_class)
    if issubclass(model_class, EvolutionaryAlgorithm):
        kwargs.update(evaluator="in_process")
    model = model_class("MlpPolicy", env, verbose=0, **kwargs)
    rows = capture_logs(model)
    model.learn(1_500, log_interval=1)
    logged = {key for row in rows for key in row}
    assert logged, "nothing was logged"
    # The study's keys are written by its callback, not the algorithms: the page lists them too.
    missing = sorted(logged - documented_keys())
    assert not missing, f"keys logged by {model_class.__name__} but not in {LOGGING_PAGE.name}: {missing}"
