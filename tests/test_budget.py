"""learn(T) spends T environment steps: it ends within 5% of T and never past it, for GA and XDDPG, whatever the env."""

import signal
import warnings
from contextlib import contextmanager

import pytest
from conftest import assert_warned_at_caller, tiny_kwargs
from gymnasium.envs.classic_control import PendulumEnv

from sb3_xddpg import GA, XDDPG, XTD3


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
@pytest.mark.slow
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


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_learn_returns_within_its_budget_on_an_env_whose_episodes_never_end(model_class):
    # PendulumEnv built directly has no TimeLimit: its episodes never end.
    model = model_class("MlpPolicy", PendulumEnv(), **tiny_kwargs(model_class))
    with time_limit(120), pytest.warns(UserWarning, match="crowned no champion.*TimeLimit"):
        model.learn(3_000)
    assert model.num_timesteps <= 3_000
    assert model.champion_generation == -1  # no cut episode counted as a finished one
    if model_class is GA:  # its generations are all it does: the first runs, cut by the budget
        assert model.generation >= 1 and model.last_generation.cut_by_budget
    else:  # a generation whose cost is unknown could eat the budget: none starts, the explorers take it all
        assert model.generation == 0 and model.explorer_timesteps == model.num_timesteps


@pytest.mark.slow
def test_a_generation_with_no_cost_estimate_yet_does_not_start_if_it_could_eat_the_budget():
    # The first generation is due after one explorer step, before any explorer episode has ended. Ten individuals
    # and two rows of three held-out episodes cost 16 episodes of at most 200 steps (Pendulum's TimeLimit): more than
    # the 1,999 left. (A tenth of the budget holds no final challenge.)
    kwargs = dict(generation_freq=1, population_size=10, champion_eval_episodes=3, champion_budget=0.1)
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, **kwargs))
    with pytest.warns(UserWarning, match=r"crowned no champion: learn\(\) ran no generation.*a budget of about \d+"):
        model.learn(2_000)
    assert model.generation == 0 and model.eval_timesteps == 0 and not model.champion_state.crowned
    assert model.num_timesteps == 2_000


@pytest.mark.slow
@pytest.mark.parametrize("async_generations", [False, True])
@pytest.mark.parametrize("n_envs, budget", [(3, 2_011), (4, 3_001)])
def test_several_explorers_end_within_n_envs_minus_one_of_the_budget(n_envs, budget, async_generations):
    # A VecEnv steps all its envs at once, as SB3's DDPG does: the last explorer step may pass T by n_envs - 1.
    from stable_baselines3.common.env_util import make_vec_env

    kwargs = dict(async_generations=True, n_eval_workers=1) if async_generations else {}
    model = XDDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=n_envs), **tiny_kwargs(XDDPG, **kwargs))
    try:
        model.learn(budget)
        assert budget <= model.num_timesteps <= budget + n_envs - 1
        assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
        resumed = model.num_timesteps + 1_000
        model.learn(1_000, reset_num_timesteps=False)
        assert resumed <= model.num_timesteps <= resumed + n_envs - 1
    finally:
        model.close_population_evaluator()


@pytest.mark.slow
@pytest.mark.parametrize("budget", [1_900, 2_500])
def test_an_asynchronous_generation_and_the_explorers_stepping_meanwhile_stay_within_the_budget(budget):
    # One generation (4 episodes of 200 steps) submitted after 1,000 explorer steps; its evaluation reports "not
    # ready" until it is waited for, as a slow population env would: the explorers must wait for it once they
    # have taken the steps it leaves them, rather than run to the budget and fold it in past it.
    model = XDDPG(
        "MlpPolicy",
        "Pendulum-v1",
        **tiny_kwargs(XDDPG, async_generations=True, n_eval_workers=1, generation_freq=1_000, champion_eval_episodes=0),
    )
    submit = model.population_evaluator.submit

    def slow_submit(*args, **kwargs):
        pending = submit(*args, **kwargs)
        pending.ready = lambda: False
        return pending

    model.population_evaluator.submit = slow_submit
    try:
        model.learn(budget)
    finally:
        model.close_population_evaluator()
    assert model.generation == 1 and model.eval_timesteps == 800
    assert 0.95 * budget <= model.num_timesteps <= budget
    assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps


def test_a_ga_checkpoint_callback_counted_in_generations_that_would_never_save_is_warned_about(tmp_path):
    from stable_baselines3.common.callbacks import CheckpointCallback

    from sb3_xddpg import EnvStepCallback

    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    # A DDPG script's save_freq: the GA calls callbacks once per generation, and 3,000 steps make about 2.
    message = r"CheckpointCallback\(save_freq=1000\) counts generations.*EnvStepCallback"
    with pytest.warns(UserWarning, match=message) as record:
        model.learn(3_000, callback=CheckpointCallback(1_000, str(tmp_path / "generations")))
    assert_warned_at_caller(record, "counts generations")
    assert not list((tmp_path / "generations").glob("*.zip"))
    # Wrapped, it counts environment steps and saves.
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA)).learn(
            3_000, callback=EnvStepCallback(CheckpointCallback(1_000, str(tmp_path / "steps")))
        )
    assert len(list((tmp_path / "steps").glob("*.zip"))) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_the_progress_bar_shows_every_environment_step(model_class):
    from stable_baselines3.common.callbacks import BaseCallback

    class Watch(BaseCallback):
        """What the bar lags behind num_timesteps: read at a GA's generation, or at the end of an XDDPG rollout (a
        user's callback comes before SB3's progress bar, which adds an XDDPG explorer step after it)."""

        def __init__(self):
            super().__init__()
            self.lags = set()

        def _on_step(self):
            if isinstance(self.model, GA):
                self.lags.add(self.model.num_timesteps - self.model._progress_bar.pbar.n)
            return True

        def _on_rollout_end(self):
            self.lags.add(self.model.num_timesteps - self.model._progress_bar.pbar.n)

    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class))
    model.learn(1_500)
    start = model.num_timesteps
    watch = Watch()
    model.learn(3_000, callback=watch, reset_num_timesteps=False, progress_bar=True)
    # The bar shows the steps of this learn, explorers' and evaluations' (held-out episodes included), all along.
    assert watch.lags == {start}
    assert model._progress_bar.pbar.n == model.num_timesteps - start > 0.95 * 3_000
    assert model.eval_timesteps > 0 and model.held_out_timesteps > 0


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_callbacks_see_every_step_the_model_counts(model_class):
    # SB3's test_callbacks with XDDPG standing in for DDPG. At 600 steps no generation fits, and the final
    # challenge (the agent's held-out episodes, one and a new champion's one: 70% of 600 holds no more) takes the last
    # 400, after the last on_step: its steps must reach the callbacks' counters too.
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EveryNTimesteps

    event = EveryNTimesteps(n_steps=50, callback=CheckpointCallback(save_freq=1, save_path="unused", verbose=0))
    checkpoint = CheckpointCallback(save_freq=10_000, save_path="unused")
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, champion_budget=0.7))
    model.learn(600, callback=CallbackList([event, checkpoint]))
    assert model.final_challenge.timesteps < model.num_timesteps == 600
    for callback in (event, event.callback, checkpoint):
        assert callback.num_timesteps == model.num_timesteps, type(callback).__name__


# The budget rule's arithmetic, on its own.


def settings(**changes):
    from sb3_xddpg.common.checks import GASettings

    args = dict(
        population_size=10,
        n_eval_episodes=1,
        elite_fraction=0.2,
        tournament_size=3,
        crossover_prob=0.5,
        mutation_sigma=0.3,
        mutation_rate=0.1,
        n_champion_candidates=2,
        champion_eval_episodes=3,
        champion_budget=0.1,
        common_random_numbers=False,
        population_env=None,
        evaluator="in_process",
        n_eval_workers=None,
        eval_timeout=None,
    )
    return GASettings.from_args({**args, **changes})


def test_the_champion_plays_twice_and_a_new_champion_once():
    from sb3_xddpg.common.budget import episodes_per_generation
    from sb3_xddpg.common.champion import champion_plays

    assert champion_plays(crowned=True) == 3 and champion_plays(crowned=False) == 1
    # 10 individuals x 1 episode, then 3 episodes for each of 2 candidates and the champion's 3 rows (or 1).
    assert episodes_per_generation(settings(), crowned=False) == 10 + 3 * (2 + 1)
    assert episodes_per_generation(settings(), crowned=True) == 10 + 3 * (2 + 3)
    assert episodes_per_generation(settings(n_eval_episodes=2, champion_eval_episodes=0), crowned=True) == 20


def test_a_first_generation_is_priced_at_its_episodes():
    from sb3_xddpg.common.budget import first_generation_cost

    assert first_generation_cost(None, 19) is None  # no length known: no price, so no generation starts
    assert first_generation_cost(200.0, 19) == 3_800
    assert first_generation_cost(100.5, 3) == 302  # rounded up: never under the cost


def test_a_challenge_fits_the_champions_share_of_every_step_so_far():
    from sb3_xddpg.common.budget import challenge_fits

    share = dict(champion_budget=0.1, total=0, final_reserve=0)
    # 800 held-out steps after 10,800 steps: 800 <= 0.1 * 11,600.
    assert challenge_fits(800, steps=10_800, held_out=0, **share)
    assert not challenge_fits(800, steps=10_800, held_out=400, **share)  # 1,200 > 1,160
    # The final challenge's reserve is set aside in proportion to the budget spent: half of 400 at half of 23,200.
    reserved = dict(champion_budget=0.1, total=23_200, final_reserve=400)
    assert challenge_fits(800, steps=10_800, held_out=0, **reserved)  # 800 <= 1,160 - 200
    assert not challenge_fits(800, steps=10_800, held_out=200, **reserved)  # 1,000 > 960


def test_the_final_challenge_takes_the_challengers_and_episodes_its_share_holds():
    from sb3_xddpg.common.budget import final_challenge_shape

    s = settings(champion_budget=0.1)
    # 0.1 * 100,000 - 4,000 = 6,000 held-out steps, rows of 3 episodes of 500 steps: 4 rows, 3 of them the champion's.
    assert final_challenge_shape(s, 100_000, 4_000, 500.0, crowned=True, n_final_challengers=3) == (1, 3)
    assert final_challenge_shape(s, 100_000, 4_000, 500.0, crowned=False, n_final_challengers=3) == (3, 3)
    assert final_challenge_shape(s, 100_000, 4_000, 500.0, crowned=False, n_final_challengers=2) == (2, 3)  # at most
    # Less than one challenger's 3 episodes: the learner's actor alone, at fewer episodes, down to one per row.
    assert final_challenge_shape(s, 100_000, 5_000, 500.0, crowned=True, n_final_challengers=3) == (1, 2)
    assert final_challenge_shape(s, 100_000, 7_500, 500.0, crowned=True, n_final_challengers=3) == (1, 1)
    assert final_challenge_shape(s, 100_000, 9_000, 500.0, crowned=True, n_final_challengers=3) == (0, 0)  # none fits
    # The steps left in learn bound it too.
    assert final_challenge_shape(s, 100_000, 4_000, 500.0, True, 3, steps_left=2_000) == (1, 1)
    assert final_challenge_shape(s, 100_000, 0, None, crowned=True, n_final_challengers=3) is None  # no price yet
    assert final_challenge_shape(settings(champion_eval_episodes=0), 100_000, 0, None, True, 3) == (0, 0)


def test_challenge_shapes_keep_the_strongest_challengers_then_fewer_episodes():
    from sb3_xddpg.common.budget import challenge_shapes

    assert list(challenge_shapes(3, 3)) == [(3, 3), (2, 3), (1, 3), (1, 2), (1, 1)]
    assert list(challenge_shapes(1, 1)) == [(1, 1)]
    assert list(challenge_shapes(0, 3)) == []


def test_limits_and_the_asynchronous_split():
    from sb3_xddpg.common.budget import async_evaluation_steps, episode_limit

    assert episode_limit(None, 7) is None
    assert episode_limit(100, 7) == 14 and episode_limit(3, 7) == 1  # an episode takes a step at least
    assert async_evaluation_steps(10_000, None) == 10_000  # unknown cost: the evaluation may take it all
    assert async_evaluation_steps(10_000, 1_000) == 5_000  # half the budget left, more than twice the cost
    assert async_evaluation_steps(10_000, 4_000) == 8_000  # twice the cost
    assert async_evaluation_steps(5_000, 4_000) == 5_000  # never more than is left
