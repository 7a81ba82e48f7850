"""
Which final-challenge rule deploys the better policy, simulated on measured returns.

Every finished study run in ``docs/study_*`` whose ``final.json`` holds the 50-episode returns of the agent and
the champion (and, since 0.6, of the population's best: an elite) is a case. The final challenge is replayed
``--trials`` times per case by drawing its episodes, with replacement, from each contestant's measured returns;
the champion starts with ``--pool`` trial returns of earlier generations. A rule's result is the measured
(50-episode) mean of the policy it deploys, minus the better of the agent's and the champion's: the tuning
issue's goal is an average of at least -10. It prints, per rule, the mean of that difference over the cases of
each env, the share of cases whose mean is within 10 (``within 10``), the share of single challenges that deploy
a policy more than 10 below (``missed``), and the trial episodes each contestant plays::

    python benchmarks/deployed_rule.py --trials 2000   # the table in docs/results.md
    python benchmarks/deployed_rule.py --growing --seeds 0 1 2   # the rule itself, where episodes grow

With ``--growing`` it measures the package's rule itself where episodes end early: XDDPG and XTD3 with the champion
rule's defaults train on ``tests/growing_episodes.py`` (episodes of 1-2 steps for a poor policy, 100 for a good one;
small networks and 1,000-step generations), and the agent, the champion before the final challenge and the
deployed policy each play 50 fresh episodes; it prints each run's deployed mean minus the better of the other two,
and that gap in standard errors.

Rules (``layout/criterion``): ``all`` plays the agent, the elites and the champion (its trial and its estimate
rows, as the package does); ``pair`` plays only the agent and the champion. Both split the same ``--episodes``
among their rows. ``mean`` crowns the best trial mean that beats the champion's pooled trial mean (sb3-xddpg
0.6); ``lcb`` compares the means less one standard error of each (``std / sqrt(n)``, the champion's over its
pool).
"""

import argparse
import glob
import json
import os
from collections import defaultdict

import numpy as np

RULES = ("all/mean", "all/lcb", "pair/mean", "pair/lcb")


def cases(root: str) -> list[tuple[str, str, dict[str, np.ndarray]]]:
    """:return: (env, run, {member: measured returns}) of every run with the agent's and champion's returns"""
    found = []
    for path in sorted(glob.glob(os.path.join(root, "study_*", "**", "final.json"), recursive=True)):
        with open(path) as f:
            final = json.load(f)
        members = final.get("distributions", {})
        if "agent" not in members or "champion" not in members:
            continue
        returns = {name: np.asarray(members[name]["returns"], dtype=np.float64) for name in members}
        deployed = returns.pop("deployed", None)
        if deployed is not None and not any(np.array_equal(deployed, r) for r in returns.values()):
            returns["crowned_elite"] = deployed  # an elite the final challenge crowned: it was a contestant
        found.append((final["env_id"], os.path.relpath(os.path.dirname(path), root), returns))
    return found


def score(returns: np.ndarray, criterion: str) -> float:
    """:return: The criterion's value of one contestant's trial returns"""
    if criterion == "mean":
        return float(returns.mean())
    return float(returns.mean() - returns.std(ddof=1) / np.sqrt(len(returns)))


def deploy(members: dict[str, np.ndarray], rule: str, n_episodes: int, pool: int, rng: np.random.Generator) -> tuple[str, int]:
    """:return: The member a rule deploys in one simulated final challenge, and the episodes each row played"""
    layout, criterion = rule.split("/")
    challengers = ["agent"] + ([m for m in members if m not in ("agent", "champion")] if layout == "all" else [])
    n = max(n_episodes // (len(challengers) + 2), 2)  # + the champion's trial and estimate rows
    draw = {m: rng.choice(members[m], size=n) for m in challengers}
    champion_pool = rng.choice(members["champion"], size=pool + n)
    bar = score(champion_pool, criterion)
    best = max(challengers, key=lambda m: score(draw[m], criterion))
    return (best if score(draw[best], criterion) > bar else "champion"), n


def growing(seeds: list[int], timesteps: int) -> None:
    """Print the deployed policy against the agent and the champion before the final challenge, on growing episodes."""
    import sys

    import torch as th
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from growing_episodes import ENV_ID

    from sb3_xddpg import XDDPG, XTD3

    th.set_num_threads(1)
    print("| algorithm | seed | agent | champion before the final challenge | deployed | deployed - better | in SE |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for model_class in (XDDPG, XTD3):
        for seed in seeds:
            kwargs = dict(policy_kwargs=dict(net_arch=[32, 32]), evaluator="in_process", buffer_size=20_000, seed=seed)
            model = model_class("MlpPolicy", make_vec_env(ENV_ID, seed=seed), generation_freq=1_000, **kwargs)
            model.learn(timesteps)
            env = make_vec_env(ENV_ID, seed=10_000 + seed)
            final = model.final_challenge
            policies = {"agent": model, "deployed": model.champion}
            if final is not None and final.previous_champion is not None:
                policies["champion"] = model.individual(final.previous_champion)
            returns = {
                name: np.asarray(evaluate_policy(policy, env, n_eval_episodes=50, return_episode_rewards=True)[0])
                for name, policy in policies.items()
            }
            better = max((r for name, r in returns.items() if name != "deployed"), key=np.mean)
            error = better.std(ddof=1) / np.sqrt(len(better))
            gap = returns["deployed"].mean() - better.mean()
            champion = f"{returns['champion'].mean():.1f}" if "champion" in returns else "-"
            cells = [model_class.__name__, seed, f"{returns['agent'].mean():.1f}", champion]
            cells += [f"{returns['deployed'].mean():.1f}", f"{gap:+.1f}", f"{gap / max(error, 1e-9):+.1f}"]
            print("| " + " | ".join(str(c) for c in cells) + " |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--growing", action="store_true", help="measure the rule itself on growing episodes")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="--growing: the seeds")
    parser.add_argument("--timesteps", type=int, default=12_000, help="--growing: each run's budget")
    parser.add_argument("--root", default=os.path.join(os.path.dirname(__file__), "..", "docs"))
    parser.add_argument("--episodes", type=int, default=35, help="trial episodes of the final challenge, all rows")
    parser.add_argument("--pool", type=int, default=3, help="the champion's trial returns before the final challenge")
    parser.add_argument("--trials", type=int, default=2000, help="replays per run and rule")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--verbose", action="store_true", help="print each run's result and picks")
    args = parser.parse_args()
    if args.growing:
        growing(args.seeds, args.timesteps)
        return
    rng = np.random.default_rng(args.seed)
    found = cases(args.root)
    print(f"{len(found)} runs with the agent's and the champion's measured returns")
    table: dict[tuple[str, str], list[float]] = defaultdict(list)
    missed: dict[tuple[str, str], list[float]] = defaultdict(list)
    per_row: dict[tuple[str, str], list[int]] = defaultdict(list)
    for env, run, members in found:
        means = {m: float(r.mean()) for m, r in members.items()}
        better = max(means["agent"], means["champion"])
        for rule in RULES:
            picks = [deploy(members, rule, args.episodes, args.pool, rng) for _ in range(args.trials)]
            per_row[(env, rule)].append(picks[0][1])
            deployed = np.asarray([means[m] for m, _ in picks])
            table[(env, rule)].append(float(deployed.mean()) - better)
            missed[(env, rule)].append(float(np.mean(deployed < better - 10)))
            if args.verbose:
                share = {m: np.mean([p == m for p, _ in picks]) for m in members}
                print(f"  {run} {rule}: {table[(env, rule)][-1]:+.1f}", {m: round(float(v), 2) for m, v in share.items()})
    header = f"{'env':28s} {'rule':10s} {'runs':>4s} {'episodes':>8s} {'deployed - max(agent, champion)':>32s}"
    print(f"{header} {'within 10':>9s} {'missed':>6s}")
    for (env, rule), diffs in sorted(table.items()):
        d = np.asarray(diffs)
        sem = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
        print(
            f"{env:28s} {rule:10s} {len(d):4d} {np.mean(per_row[(env, rule)]):8.1f} {d.mean():+25.1f} +- {sem:4.1f}"
            f" {np.mean(d >= -10):9.0%} {np.mean(missed[(env, rule)]):6.0%}"
        )


if __name__ == "__main__":
    main()
