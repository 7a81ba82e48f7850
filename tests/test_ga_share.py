"""The population's share of env steps follows who wins the generations (``ga_share_bounds``)."""

from types import SimpleNamespace

import pytest
from conftest import capture_logs
from test_bridges import bandit_model

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.xtd3.allocation import interval_for_share, next_allocation, next_ga_share


def test_the_share_halves_after_a_win_and_doubles_after_a_loss_within_its_bounds():
    assert next_ga_share(0.4, (0.1, 0.5), learner_won=True) == 0.2
    assert next_ga_share(0.15, (0.1, 0.5), learner_won=True) == 0.1
    assert next_ga_share(0.3, (0.1, 0.5), learner_won=False) == 0.5
    assert interval_for_share(0.5, 1_000) == 1_000 and interval_for_share(0.2, 1_000) == 4_000
    assert interval_for_share(0.99, 10) == 1  # never below one explorer step
    assert next_allocation(700, None, True, None, None, 1_000) == (700, None)  # neither rule: as it was


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_the_interval_gives_the_population_its_share_of_the_last_generations_steps(model_class):
    model = bandit_model(model_class, ga_share_bounds=(0.1, 0.5))
    assert model.ga_share == 0.5  # a share starts at its high bound
    model.budget.last_generation_timesteps = 1_000
    for rank, share, interval in ((1, 0.25, 3_000), (2, 0.125, 7_000), (1, 0.1, 9_000), (5, 0.2, 4_000)):
        model._follow_the_learner(SimpleNamespace(injected_rank=rank, cut_by_budget=False))
        assert (model.ga_share, model.generation_interval) == (share, interval)
    model._follow_the_learner(SimpleNamespace(injected_rank=1, cut_by_budget=True))  # a cut generation says nothing
    assert model.ga_share == 0.2


def test_a_run_logs_its_share_and_keeps_it_through_save_and_load(tmp_path):
    model = bandit_model(XDDPG, ga_share_bounds=(0.05, 0.5))
    rows = capture_logs(model)
    model.learn(600)
    shares = [row["ga/share"] for row in rows if "ga/share" in row]
    assert shares and all(0.05 <= share <= 0.5 for share in shares)
    model.save(tmp_path / "model.zip")
    loaded = XDDPG.load(tmp_path / "model.zip")
    assert loaded.ga_share == model.ga_share and loaded.generation_interval == model.generation_interval
    narrower = XDDPG.load(tmp_path / "model.zip", ga_share_bounds=(0.6, 0.8))
    assert narrower.ga_share == 0.8  # a share outside new bounds starts again at the high one
    assert XDDPG.load(tmp_path / "model.zip", ga_share_bounds=None).ga_share is None


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (dict(ga_share_bounds=(0.5, 0.1)), r"ga_share_bounds must be None or \(low, high\) with 0 < low <= high < 1"),
        (dict(ga_share_bounds=(0.0, 0.5)), r"0 < low <= high < 1, got \(0.0, 0.5\)"),
        (dict(ga_share_bounds=(0.1, 1.0)), r"0 < low <= high < 1, got \(0.1, 1.0\)"),
        (dict(ga_share_bounds=0.3), r"0 < low <= high < 1, got 0.3"),
        (dict(ga_share_bounds=(0.1, 0.5), generation_freq_bounds=(25, 100)), r"give one, got ga_share_bounds"),
    ],
)
def test_ga_share_bounds_are_checked(overrides, match):
    with pytest.raises(ValueError, match=match):
        bandit_model(XDDPG, **overrides)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_shares_first_generation_comes_one_interval_after_learning_starts_with_the_learner_trained(model_class):
    firsts = {}
    for bounds in (None, (0.1, 0.5)):
        model = bandit_model(model_class, ga_share_bounds=bounds, learning_starts=200)
        seen = []

        def recorded(model=model, run=model.run_scheduled_generation, seen=seen):
            seen.append((model.explorer_timesteps, model._n_updates))  # when it runs, and what the learner had
            return run()

        model.run_scheduled_generation = recorded
        model.learn(400)
        firsts[bounds] = seen[0]
    assert firsts[None] == (50, 0)  # a fixed interval counts from the start: the learner has not trained yet
    explorer, updates = firsts[(0.1, 0.5)]
    assert explorer == 250 and updates > 40  # a share follows a learner that trains: its interval counts from 200


def test_a_budget_too_short_for_a_shares_first_generation_says_it_waits_for_learning_starts():
    model = bandit_model(XDDPG, ga_share_bounds=(0.1, 0.5), learning_starts=200)
    model.learn(240)
    assert model.generation == 0
    reason = model.no_champion_reason()
    assert "generations come every 50 explorer steps, the first after 200 more" in reason
    assert "so a budget of about 264 would hold one" in reason  # 200 + 50 + one generation's 14 steps
