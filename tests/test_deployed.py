"""The deployed policy (``model.champion``) is never the worse of the champion, the agent and the fittest elites:
near the end of ``learn`` they challenge the champion on held-out episodes (the final challenge), within the budget."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_kwargs
from gymnasium import spaces

from sb3_xddpg import GA, XDDPG, XTD3
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor


class ActionBandit(gym.Env):
    """One-step episodes whose return is the action plus N(0, 0.05): a constant policy's mean is its action."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), float(action[0] + self.np_random.normal(0.0, 0.05)), True, False, {}


def constant_policy(model, action: float) -> th.Tensor:
    """:return: Flat parameters of an actor that always plays ``action``"""
    actor = model.new_actor()
    with th.no_grad():
        for parameter in actor.parameters():
            parameter.zero_()
        actor.mu[-2].bias.fill_(float(np.arctanh(action)))
    return actor_to_vector(actor)


def bandit_model(model_class=XDDPG, **overrides) -> XTD3:
    defaults = dict(champion_eval_episodes=5, generation_freq=20, learning_starts=50)
    kwargs = tiny_kwargs(model_class, **{**defaults, **overrides})
    return model_class("MlpPolicy", ActionBandit(), population_env=ActionBandit, **kwargs)


def give_champion(model, action: float) -> None:
    """Make a constant policy the champion, with returns that say so."""
    returns = th.full((10,), action, dtype=th.float64)
    model.champion_state.crown(constant_policy(model, action), returns, model.generation, held_out=True)
    model.champion_state.trial_returns = returns.clone()


# The agent is the learner's actor: XTD3's is TD3's, trained with a delay, the one the final challenge must take.
@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
@pytest.mark.parametrize("agent, champion, crowned", [(0.5, -0.5, True), (-0.9, 0.2, False)])
def test_the_better_of_agent_and_champion_is_deployed(model_class, agent, champion, crowned):
    model = bandit_model(model_class)
    model.learn(300)
    give_champion(model, champion)
    vector_to_actor(constant_policy(model, agent), model.actor)
    model.population_fitness[:] = float("nan")  # no elite challenges: the agent alone
    model._total_timesteps = model.num_timesteps + 1_000  # the budget of a learn call that goes on
    steps = model.num_timesteps
    result = model.play_final_challenge(model._total_timesteps)
    assert result.crowned is crowned and model.final_challenge is result
    assert th.equal(result.previous_champion, constant_policy(model, champion))
    deployed = model.champion.predict(np.zeros(2, np.float32), deterministic=True)[0][0]
    assert deployed == pytest.approx(max(agent, champion), abs=1e-5)
    # Its episodes are environment steps: the agent's trial, the champion's trial and estimate (lengthened by the
    # rounds champion_budget allows), a new champion's estimate.
    played = model.num_timesteps - steps
    assert result.trial_episodes > 5
    assert played == sum(r.n_steps for r in result.held_out) == 3 * result.trial_episodes + (5 if crowned else 0)
    assert model.held_out_timesteps >= played
    if crowned:  # a new champion's fitness rests on fresh episodes, not on the trial that crowned it
        assert len(model.champion_returns) == 5 and abs(float(model.champion_fitness) - agent) < 0.1


@pytest.mark.parametrize("champion_budget", [0.05, 0.3])
def test_the_final_trial_takes_the_rounds_what_is_left_of_champion_budget_holds(champion_budget):
    model = bandit_model(champion_budget=champion_budget)
    model.learn(300)
    give_champion(model, 0.45)
    vector_to_actor(constant_policy(model, 0.5), model.actor)
    model.population_fitness[:] = float("nan")  # the agent against the champion: three trial rows
    total = model.num_timesteps + 1_000
    model._total_timesteps = total
    held_out = model.held_out_timesteps
    allowance = int(champion_budget * total) - held_out
    result = model.play_final_challenge(total)
    # Rounds of one episode per row while a round (3 steps) fits what is left after a new champion's 5 episodes.
    expected = 5 + max(0, (allowance - 5 - 3 * 5) // 3)
    assert result.trial_episodes == expected
    assert model.held_out_timesteps - held_out == 3 * expected + (5 if result.crowned else 0) <= max(allowance, 20)
    assert model.held_out_timesteps <= max(champion_budget * total, held_out + 20)
    # 0.5 against 0.45 with noise 0.05: the agent wins its trial and is crowned on 5 fresh episodes.
    assert result.crowned and len(model.champion_returns) == 5


@pytest.mark.slow
def test_learn_ends_with_the_agent_challenge_within_the_budget():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    model.learn(3_000)
    challenge = model.final_challenge
    assert challenge is not None and challenge.held_out, "the steps kept for the agent's challenge were spent elsewhere"
    assert not any(r.n_cut for r in challenge.held_out)
    assert 0.95 * 3_000 <= model.num_timesteps <= 3_000
    assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
    assert model.held_out_timesteps >= sum(r.n_steps for r in challenge.held_out)
    model.learn(3_000)  # each learn call ends with its own
    assert model.final_challenge is not challenge and model.final_challenge.held_out


def test_without_a_champion_the_agent_is_deployed():
    model = bandit_model(generation_freq=10_000)  # no generation in the budget
    model.learn(300)
    assert model.generation == 0
    assert model.final_challenge.crowned and model.final_challenge.previous_champion is None
    assert model.champion_generation == 0 and len(model.champion_returns) == 5  # estimated on fresh episodes
    # The explorers took the steps the challenge left, and trained nothing: the deployed actor is the agent.
    assert model.final_challenge.timesteps < model.num_timesteps
    assert th.equal(model.champion_state.params, actor_to_vector(model.actor))


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_the_crowned_agent_is_the_actor_learn_ends_with(model_class):
    # Its held-out steps earn their updates before the final challenge is played, and the explorer steps it leaves
    # train nothing: the deployed copy is not the agent of some thousand updates earlier.
    model = bandit_model(model_class, generation_freq=10_000, genetic_updates_per_step=1.0)
    model.learn(300)
    challenge = model.final_challenge
    assert challenge.crowned and challenge.timesteps < model.num_timesteps  # explorer steps followed it
    assert th.equal(model.champion_state.params, actor_to_vector(model.actor))
    assert model.genetic_updates == challenge.n_steps > 0  # one-step episodes: priced exactly


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_final_challenge_the_agent_loses_earns_every_held_out_step_its_updates(model_class, monkeypatch):
    # The updates are prepaid at the challenge's expected cost; the steps beyond it still earn theirs afterwards.
    model = bandit_model(model_class, genetic_updates_per_step=1.0)
    model.learn(300)
    give_champion(model, 0.2)
    vector_to_actor(constant_policy(model, -0.9), model.actor)
    model.population_fitness[:] = float("nan")
    monkeypatch.setattr(model.budget, "expected_final_challenge_cost", lambda total_timesteps: 1)  # priced short
    before = model.genetic_updates
    result = model.play_final_challenge(model.num_timesteps + 1_000)
    assert not result.crowned and result.n_steps > 1
    assert model.genetic_updates - before == result.n_steps


def test_with_the_best_in_history_rule_there_is_no_agent_challenge():
    model = bandit_model(champion_eval_episodes=0)
    model.learn(300)
    assert model.final_challenge is None and model.held_out_timesteps == 0


def test_the_final_challenge_crowns_an_elite_the_paced_challenges_never_tried():
    # A rare challenge (champion_budget) leaves the champion behind the population; the final one catches up.
    model = GA("MlpPolicy", ActionBandit(), population_env=ActionBandit, **tiny_kwargs(GA, champion_budget=0.1))
    model.learn(200)
    give_champion(model, -0.5)
    model.population[1] = constant_policy(model, 0.7)
    model.population_fitness[:] = float("nan")
    model.population_fitness[1] = 0.7  # an elite of the last generation
    result = model.play_final_challenge(model.num_timesteps + 1_000)  # 10% of it holds the final challenge
    assert result.crowned and th.equal(model.champion_params, model.population[1])
    assert model.champion.predict(np.zeros(2, np.float32), deterministic=True)[0][0] == pytest.approx(0.7, abs=1e-5)


def test_ga_learn_ends_with_the_final_challenge_within_the_budget():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, champion_budget=0.2))
    model.learn(6_000)
    challenge = model.final_challenge
    assert challenge is not None and challenge.held_out and not any(r.n_cut for r in challenge.held_out)
    assert 0.95 * 6_000 <= model.num_timesteps <= 6_000


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_the_champion_rule_with_the_final_challenge_stays_within_champion_budget(model_class):
    # 200-step episodes: a final challenge of one challenger costs 4 episodes (800 steps), which 20% of 10,000 holds
    # beside the generations' challenges.
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, champion_budget=0.2))
    model.learn(10_000)
    assert model.final_challenge is not None and model.final_challenge.held_out
    assert 0 < model.held_out_timesteps <= 0.2 * 10_000
    # At 4,000 steps, 20% (800 steps) less the first generation's challenge holds none: it is not played, and the
    # generations and explorers keep the whole budget.
    small = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, champion_budget=0.2))
    small.learn(4_000)
    assert small.final_challenge is None and 0 < small.held_out_timesteps <= 0.2 * 4_000
    assert small.num_timesteps >= 0.95 * 4_000


def test_the_champion_budget_is_a_fraction_of_every_env_step_the_explorers_included():
    # XDDPG at 10,000 steps of which 1,000 were the population's: a challenge of 4 rows of 200-step episodes (800
    # steps) fits 10% of the env steps, though not 10% of the evaluation steps.
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, champion_budget=0.1))
    model.budget.eval_timesteps = 1_000
    assert model.budget.challenge_shape(1, 200.0, 800, overdue=False, num_timesteps=10_000, total_timesteps=0) == (
        1,
        1,
    )  # one challenger, one episode
    model.budget.held_out_timesteps = 400  # 400 + 800 > 10% of 11,600
    assert model.budget.challenge_shape(1, 200.0, 800, overdue=False, num_timesteps=10_000, total_timesteps=0) is None


# Episodes that grow with the policy: the champion rule must price and contest them (the deployed-policy issue).


def test_a_held_out_episode_is_priced_at_the_envs_time_limit():
    from growing_episodes import ENV_ID

    model = XDDPG("MlpPolicy", ENV_ID, **tiny_kwargs(XDDPG))
    model.budget.longest_episode = 3  # a population of poor policies: its episodes end at once
    assert model.budget.episode_length_estimate() == 100.0  # a good one's last the TimeLimit: a whole one must fit
    bandit = bandit_model()  # no TimeLimit: the longest episode seen
    bandit.budget.longest_episode = 3
    assert bandit.budget.episode_length_estimate() == 3.0


def test_a_challenge_the_share_cannot_hold_whole_plays_the_strongest_challenger_fewer_episodes():
    model = XDDPG(
        "MlpPolicy",
        "Pendulum-v1",
        **tiny_kwargs(XDDPG, champion_eval_episodes=3, n_champion_candidates=2, champion_budget=0.1),
    )
    total = 0
    # 10% of 10,800 steps holds 4 rows of one 200-step episode (the challenger, the champion's trial and estimate, a
    # new champion's), not 3 episodes of them (2,400 steps): the injected actor alone, one episode each.
    assert model.budget.challenge_shape(2, 200.0, 800, overdue=False, num_timesteps=10_000, total_timesteps=total) == (1, 1)
    model.budget.held_out_timesteps = 2_000
    assert model.budget.challenge_shape(2, 200.0, 800, overdue=False, num_timesteps=10_000, total_timesteps=total) is None
    # Unchallenged for too long, a challenge may take what is left of the whole learn's share (10% of 100,000).
    total = 100_000
    assert model.budget.challenge_shape(2, 200.0, 800, overdue=False, num_timesteps=10_000, total_timesteps=total) is None
    assert model.budget.challenge_shape(2, 200.0, 800, overdue=True, num_timesteps=10_000, total_timesteps=total) == (2, 3)
    model.budget.held_out_timesteps = 9_000  # the share of the whole learn is spent but for 1,000 steps
    assert model.budget.challenge_shape(2, 200.0, 800, overdue=True, num_timesteps=10_000, total_timesteps=total) is None


def test_a_trial_winner_whose_fresh_episodes_the_budget_cuts_is_crowned_on_its_trial():
    model = bandit_model()
    model.learn(300)
    give_champion(model, -0.5)
    winner = constant_policy(model, 0.5)
    origins = np.zeros(1, dtype=np.int8)
    # One-step episodes: the trial's 3 rows of 5 episodes fit 15 steps, a new champion's 5 fresh episodes do not.
    duel = model.search.duel(winner[None], origins, 15, False, 5)
    assert duel.crowned == 0 and th.equal(model.champion_params, winner)
    assert not model.champion_state.held_out  # its fitness is the trial it won: biased by that selection
    assert len(model.champion_returns) == 5 and float(model.champion_fitness) == pytest.approx(0.5, abs=0.1)


def test_a_nan_in_a_new_champions_fresh_episodes_does_not_crown_it():
    model = bandit_model()
    model.learn(300)
    give_champion(model, -0.5)
    champion = model.champion_params.clone()
    play = model.search._held_out_rollout

    def nan_fresh_episodes(params, max_steps, collect_transitions, n_episodes=None):
        rollout = play(params, max_steps, collect_transitions, n_episodes)
        if len(params) == 1:  # a new champion's fresh episodes: one returns NaN
            rollout.returns[0, -1] = np.nan
        return rollout

    model.search._held_out_rollout = nan_fresh_episodes
    with pytest.warns(UserWarning, match=r"challenger 0 .*won its trial.*nan.*never the champion"):
        duel = model.search.duel(constant_policy(model, 0.5)[None], np.zeros(1, dtype=np.int8), None, False, 5)
    assert duel.crowned is None and duel.unconfirmed == 0
    assert th.equal(model.champion_params, champion) and np.isfinite(float(model.champion_fitness))


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_on_growing_episodes_the_deployed_policy_ends_at_the_agents_level(model_class):
    # The champion rule's defaults (champion_budget 0.1, 3 held-out episodes, 2 candidates) on an env whose episodes
    # last 1-2 steps for a poor policy and 100 for a good one; small networks and generations, so that it takes seconds.
    from conftest import capture_logs
    from growing_episodes import ENV_ID
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    kwargs = dict(policy_kwargs=dict(net_arch=[32, 32]), evaluator="in_process", buffer_size=20_000, seed=0)
    model = model_class("MlpPolicy", make_vec_env(ENV_ID, seed=0), generation_freq=1_000, **kwargs)
    logs = capture_logs(model)
    model.learn(12_000)
    final = model.final_challenge
    assert final is not None and final.trial_episodes > 0, "the final challenge decided nothing"
    env = make_vec_env(ENV_ID, seed=1_000)
    returns = {}
    for name, policy in [("agent", model), ("deployed", model.champion)]:
        returns[name] = np.asarray(evaluate_policy(policy, env, n_eval_episodes=20, return_episode_rewards=True)[0])
    if final.previous_champion is not None:
        previous = model.individual(final.previous_champion)
        returns["champion"] = np.asarray(evaluate_policy(previous, env, n_eval_episodes=20, return_episode_rewards=True)[0])
    better = max((r for name, r in returns.items() if name != "deployed"), key=np.mean)
    # Two standard errors of the difference of the two means, each estimated on 20 episodes.
    error = np.sqrt(sum(r.var(ddof=1) / len(r) for r in (better, returns["deployed"])))
    assert returns["deployed"].mean() >= better.mean() - 2 * error, {k: float(v.mean()) for k, v in returns.items()}
    since = [row["ga/generations_since_challenge"] for row in logs if "ga/generations_since_challenge" in row]
    assert since and max(since) <= 5  # the title was contested all along
