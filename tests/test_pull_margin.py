"""The pull and the hard copy act only on a lead in the duel beyond its noise (``pull_margin``)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from conftest import capture_logs
from test_bridges import bandit_model
from test_hard_copy import BAD, GOOD, duel_against

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.population import actor_to_vector
from sb3_xddpg.common.results import Duel, injected_comparison
from sb3_xddpg.xtd3.bridges import lead_noise


def duel_numbers(champion_mean, champion_std, champion_episodes, injected_mean=0.0, injected_std=1.0, episodes=3):
    return dict(
        duel_injected_mean=injected_mean, duel_injected_std=injected_std, duel_injected_episodes=episodes,
        duel_champion_mean=champion_mean, duel_champion_std=champion_std, duel_champion_episodes=champion_episodes,
    )  # fmt: skip


def test_the_noise_of_the_lead_is_the_standard_error_of_two_pooled_samples():
    rng = np.random.default_rng(0)
    champion, injected = rng.normal(1.0, 2.0, 7), rng.normal(0.0, 1.0, 3)
    numbers = duel_numbers(champion.mean(), champion.std(), 7, injected.mean(), injected.std(), 3)
    pooled = (((champion - champion.mean()) ** 2).sum() + ((injected - injected.mean()) ** 2).sum()) / (7 + 3 - 2)
    assert lead_noise(SimpleNamespace(**numbers)) == pytest.approx(math.sqrt(pooled * (1 / 7 + 1 / 3)), rel=1e-9)
    assert lead_noise(SimpleNamespace(**duel_numbers(1.0, 0.0, 1, episodes=1))) == math.inf  # no noise estimate


def test_a_generation_carries_the_trial_spreads_of_the_injected_actor_and_the_champion():
    champion = Champion(th.zeros(2))
    champion.crown(th.ones(2), th.tensor([1.0, 3.0]), 0, held_out=True)
    champion.trial_returns = th.tensor([1.0, 2.0, 6.0], dtype=th.float64)
    duel = Duel([], 3, None, np.array([0.5]), 3.0, [1], np.array([0.25]))
    numbers = injected_comparison(champion, th.zeros((2, 2)), th.zeros(2), 1, duel, False)
    assert numbers["duel_injected_std"] == 0.25
    assert numbers["duel_champion_std"] == pytest.approx(float(np.std([1.0, 2.0, 6.0])))
    assert numbers["duel_champion_episodes"] == 3


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_lead_within_the_margin_pulls_and_copies_nothing_and_one_beyond_it_does(model_class):
    model = bandit_model(model_class, elite_pull=0.25, pull_margin=2.0)
    model.learn(1)
    model.search.champion.params = th.ones_like(model.search.champion.params)
    own = actor_to_vector(model.actor)
    base = dict(champion_fitness=1.0, injected_fitness=0.0, elite_fitness=None, injected_index=0, population=own[None])
    within = SimpleNamespace(**base, **duel_numbers(1.0, 1.0, 6))  # lead 1, noise 0.76: 1.3 standard errors
    assert not model.bridge.pull(within)
    assert th.equal(actor_to_vector(model.actor), own)
    beyond = SimpleNamespace(**base, **duel_numbers(2.0, 1.0, 6))  # lead 2: 2.6 standard errors
    assert model.bridge.pull(beyond)
    assert th.allclose(actor_to_vector(model.actor), 0.75 * own + 0.25, rtol=1e-5, atol=1e-6)
    copier = bandit_model(model_class, elite_pull=0.0, pull_margin=2.0, copy_margin=0.5)
    copier.learn(1)
    assert not copier.bridge.copy_champion(within) and copier.bridge.copy_champion(beyond)


def test_each_duel_logs_the_lead_and_its_noise():
    model = bandit_model(XDDPG, elite_pull=0.25, pull_margin=1.0, champion_eval_episodes=3, champion_budget=1.0)
    model.learn(60)
    _, result = duel_against(model, GOOD, BAD)
    rows = capture_logs(model)
    model.bridge.after_generation(result)
    model.logger.dump(0)
    assert rows[-1]["ga/copy_lead"] == pytest.approx(1.9575)
    assert result.duel_injected_episodes == 3 and rows[-1]["ga/lead_noise"] == pytest.approx(0.0)  # a bandit
    assert rows[-1]["ga/pulled"] == 1


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (dict(pull_margin=-1.0), r"pull_margin must be a finite number >= 0.0, got -1.0"),
        (dict(pull_margin=float("inf")), r"pull_margin must be a finite number >= 0.0, got inf"),
        (dict(pull_margin=True), r"pull_margin must be a finite number >= 0.0, got True"),
        (
            dict(pull_margin=1.0, pull_target="elite"),
            r"pull_margin=1.0 is a lead in the held-out duel.*got pull_target='elite'",
        ),
    ],
)
def test_pull_margin_is_checked_at_construction_and_load(overrides, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        bandit_model(XDDPG, **overrides)
    model = bandit_model(XDDPG, pull_margin=0.5)
    model.save(tmp_path / "model.zip")
    assert XDDPG.load(tmp_path / "model.zip").bridge.settings.pull_margin == 0.5
    with pytest.raises(ValueError, match=match):
        XDDPG.load(tmp_path / "model.zip", **overrides)
