"""The hard copy (``copy_margin``): the learner replaced by a champion that beat it in the generation's duel by more
than the margin, beside the soft ``elite_pull``."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from conftest import capture_logs
from test_bridges import bandit_model, constant_actor

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor
from sb3_xddpg.xtd3.bridges import champion_lead

FIXTURES = Path(__file__).parent / "data"
GOOD, BAD = 0.45, -0.9  # returns -0.0025 and -1.96 on the bandit: the champion leads by 1.9575


def duel_against(model, champion_action, learner_action):
    """Crown a champion playing ``champion_action``, give the learner ``learner_action`` and run one generation."""
    champion = constant_actor(model, champion_action)
    returns = th.tensor([-((champion_action - 0.5) ** 2)], dtype=th.float64)
    model.search.champion.crown(champion, returns, model.generation, held_out=True)
    vector_to_actor(constant_actor(model, learner_action), model.actor)
    return champion, model.run_generation(actor_to_vector(model.actor))


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_champion_that_leads_by_more_than_the_margin_replaces_the_learner_and_its_adam_state(model_class):
    model = bandit_model(model_class, copy_margin=1.0, elite_pull=0.25)
    model.learn(60)
    assert len(model.actor.optimizer.state) > 0  # the learner has trained: Adam has moments to forget
    champion, result = duel_against(model, GOOD, BAD)
    assert champion_lead(result) == pytest.approx(1.9575)
    rows = capture_logs(model)
    model.bridge.after_generation(result)
    model.logger.dump(0)
    assert th.equal(actor_to_vector(model.actor), champion) and th.equal(actor_to_vector(model.actor_target), champion)
    assert len(model.actor.optimizer.state) == 0  # a fresh Adam state
    assert rows[-1]["ga/copied"] == 1 and rows[-1]["ga/copy_lead"] == pytest.approx(1.9575)
    assert rows[-1]["ga/pulled"] == 0  # the copy replaces the pull
    model.learn(60, reset_num_timesteps=False)  # and the learner trains on from the champion
    assert len(model.actor.optimizer.state) > 0


@pytest.mark.parametrize("margin", [None, 2.0])
def test_no_copy_when_the_setting_is_off_or_the_lead_is_within_the_margin(margin):
    model = bandit_model(XDDPG, copy_margin=margin, elite_pull=0.0)
    model.learn(60)
    target = actor_to_vector(model.actor_target)
    state = {k: dict(v) for k, v in model.actor.optimizer.state.items()}
    _, result = duel_against(model, GOOD, BAD)
    learner = actor_to_vector(model.actor)
    rows = capture_logs(model)
    model.bridge.after_generation(result)
    model.logger.dump(0)
    assert th.equal(actor_to_vector(model.actor), learner) and th.equal(actor_to_vector(model.actor_target), target)
    assert len(model.actor.optimizer.state) == len(state) > 0
    assert rows[-1]["ga/copied"] == 0


def test_a_learner_that_beat_the_champion_is_not_replaced():
    model = bandit_model(XDDPG, copy_margin=0.0, elite_pull=0.0)
    model.learn(60)
    _, result = duel_against(model, BAD, GOOD)  # the injected actor wins its trial and is crowned: no lead to copy
    learner = actor_to_vector(model.actor)
    assert champion_lead(result) is None
    model.bridge.after_generation(result)
    assert th.equal(actor_to_vector(model.actor), learner)


def test_the_lead_needs_a_duel_and_a_champion_on_at_least_as_many_trial_episodes():
    duel = dict(duel_injected_mean=-1.0, duel_champion_mean=2.0)
    assert champion_lead(SimpleNamespace(**duel, duel_injected_episodes=3, duel_champion_episodes=3)) == 3.0
    assert champion_lead(SimpleNamespace(**duel, duel_injected_episodes=3, duel_champion_episodes=6)) == 3.0
    assert champion_lead(SimpleNamespace(**duel, duel_injected_episodes=3, duel_champion_episodes=2)) is None
    no_duel = dict(duel_injected_mean=None, duel_champion_mean=-np.inf, duel_injected_episodes=0)
    assert champion_lead(SimpleNamespace(**no_duel, duel_champion_episodes=0)) is None


def test_a_run_copies_only_on_a_lead_above_the_margin():
    model = bandit_model(XDDPG, copy_margin=0.0, elite_pull=0.0, champion_budget=1.0)
    rows = capture_logs(model)
    model.learn(600)
    copies = [row for row in rows if row.get("ga/copied") == 1]
    assert copies and all(row["ga/copy_lead"] > 0.0 for row in copies)
    assert all(row["ga/copy_lead"] <= 0.0 for row in rows if row.get("ga/copied") == 0 and "ga/copy_lead" in row)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
@pytest.mark.parametrize(
    ("margin", "match"), [(-0.5, "got -0.5"), (float("inf"), "got inf"), ("1", "got '1'"), (True, "got True")]
)
def test_copy_margin_is_checked_at_construction_learn_and_load(model_class, margin, match, tmp_path):
    expected = rf"copy_margin must be None \(no hard copy\) or a finite number >= 0.0, {match}"
    with pytest.raises(ValueError, match=expected):
        bandit_model(model_class, copy_margin=margin)
    model = bandit_model(model_class, copy_margin=0.5)
    model.save(tmp_path / "model.zip")
    model.copy_margin = margin
    with pytest.raises(ValueError, match=expected):
        model.learn(10)
    with pytest.raises(ValueError, match=expected):
        model_class.load(tmp_path / "model.zip", copy_margin=margin)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_save_and_load_keep_copy_margin(model_class, tmp_path):
    model = bandit_model(model_class, copy_margin=0.25)
    model.learn(60)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    assert loaded.copy_margin == 0.25 and loaded.bridge.settings.copy_margin == 0.25
    assert loaded.bridge.actor is loaded.actor and loaded.bridge.search is loaded.search
    assert model_class.load(tmp_path / "model.zip", copy_margin=None).copy_margin is None


@pytest.mark.parametrize("stem", ["xddpg_0.5.0", "xddpg_0.6.0.dev0"])
def test_a_file_saved_before_the_hard_copy_loads_without_it(stem):
    assert XDDPG.load(FIXTURES / f"{stem}.zip").copy_margin is None
