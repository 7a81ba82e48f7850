"""
Search of the GA's settings by measurement: each trial trains ``GA`` (``[400, 300]`` actors, the in-process
evaluator, one torch thread) on one env for a budget of env steps (every step counted, held-out episodes
included) and scores its champion on 20 fresh episodes (measurement seeds no training episode used). One JSON line
per trial goes to ``benchmarks/results/ga_search.jsonl``, written when the trial ends, with the commit of the code
that ran it, so a stopped search resumes: a trial already there for this code is skipped. Run a search from a git
worktree of a fixed commit (``PYTHONPATH=<worktree>``), so that work on the package does not change it midway. ::

    python benchmarks/ga_search.py run --env Swimmer-v5 --budget 300000 --seeds 0 1 --grid one-at-a-time
    python benchmarks/ga_search.py run --env Swimmer-v5 --budget 1000000 --seeds 0 1 2 \\
        --set mutation_sigma=0.1 n_eval_episodes=1
    python benchmarks/ga_search.py report          # markdown table: setting, env, budget, seeds, mean +- s.e.

A trial's settings are the package's GA defaults overridden by ``BASE`` (for ``--grid``) and then by the trial's
own. The table gives, for each, the champion's mean over seeds with its standard error over seeds, the share of
env steps the champion rule's held-out episodes took, and the wall time.
"""

import argparse
import json
import os
import subprocess
import time
from collections import defaultdict
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_xddpg
from sb3_xddpg import GA
from sb3_xddpg.study.distribution import estimate_fitness_distribution

RESULTS = "benchmarks/results/ga_search.jsonl"
N_SCORE_EPISODES = 20
# The point the one-at-a-time grid moves away from, one setting at a time: the best single change measured before the
# search (mutation_sigma=0.1 with one fitness episode: 321.9 on Swimmer at 1M) and a champion rule held to 10% of the
# evaluation steps (the goal; with one fitness episode, every-generation challenges took half of the steps).
BASE: dict[str, Any] = dict(n_eval_episodes=1, mutation_sigma=0.1, champion_budget=0.1)
ONE_AT_A_TIME: dict[str, list[Any]] = dict(
    champion_budget=[1.0, 0.3, 0.05],
    mutation_sigma=[0.05, 0.2, 0.3, 0.5],
    mutation_rate=[0.3, 1.0],
    elite_fraction=[0.1, 0.3],
    crossover_prob=[0.0],
    population_size=[20],
    n_eval_episodes=[3],
    champion_eval_episodes=[0, 1],
)
# ERL's Swimmer settings (../shared/notes/peers.md): one episode, elite fraction 0.1, no crossover; its mutation is
# scaled to each weight, ours is not.
ERL_SWIMMER: dict[str, Any] = dict(n_eval_episodes=1, elite_fraction=0.1, crossover_prob=0.0, mutation_sigma=0.1)


class HeldOutSteps(BaseCallback):
    """Counts the env steps of the champion rule's held-out episodes (GA: ``on_step`` once per generation)."""

    def __init__(self) -> None:
        super().__init__()
        self.held_out_steps = 0

    def _on_step(self) -> bool:
        result = self.model.last_generation
        self.held_out_steps += sum(r.n_steps for r in result.held_out)
        return True


def code_version() -> str:
    """:return: The commit of the sb3_xddpg imported (a trial's results belong to the code that ran it)"""
    package = os.path.dirname(os.path.abspath(sb3_xddpg.__file__))
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=package, capture_output=True, text=True, check=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=package, capture_output=True, text=True)
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def trial_key(code: str, env_id: str, budget: int, seed: int, settings: dict[str, Any]) -> str:
    settings = dict(sorted(settings.items()))
    return json.dumps(dict(code=code, env=env_id, budget=budget, seed=seed, settings=settings), sort_keys=True)


def done_keys() -> set[str]:
    if not os.path.exists(RESULTS):
        return set()
    with open(RESULTS) as file:
        return {trial_key(r["code"], r["env"], r["budget"], r["seed"], r["settings"]) for r in map(json.loads, file)}


def run_trial(env_id: str, budget: int, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    th.manual_seed(seed)
    model = GA("MlpPolicy", env_id, policy_kwargs=dict(net_arch=[400, 300]), seed=seed, evaluator="in_process", **settings)
    counter = HeldOutSteps()
    start, cpu = time.perf_counter(), time.process_time()
    model.learn(budget, callback=counter)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    score = estimate_fitness_distribution(model.champion, env_id, N_SCORE_EPISODES, seed=1_000_003 + seed)
    model.close_population_evaluator()
    return dict(
        code=code_version(),
        env=env_id,
        budget=budget,
        seed=seed,
        settings=settings,
        champion_mean=score.mean,
        champion_std=score.std,
        champion_fitness=float(model.champion_fitness),
        champion_generation=model.champion_generation,
        env_steps=model.num_timesteps,
        held_out_steps=counter.held_out_steps,
        generations=model.generation,
        train_wall_s=wall,
        train_cpu_s=cpu,
    )


def parse_settings(pairs: list[str]) -> dict[str, Any]:
    settings = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        settings[name] = json.loads(value)
    return settings


def trials(args: argparse.Namespace) -> list[dict[str, Any]]:
    fixed = parse_settings(args.set)
    if args.grid is None:
        return [fixed]
    base = {**BASE, **fixed}
    grid = [base, {**ERL_SWIMMER, **fixed}]
    for name, values in ONE_AT_A_TIME.items():
        grid += [{**base, name: value} for value in values if base.get(name) != value]
    return grid


def run(args: argparse.Namespace) -> None:
    th.set_num_threads(1)
    code = code_version()
    done = done_keys()
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    for settings in trials(args):
        for seed in args.seeds:
            if trial_key(code, args.env, args.budget, seed, settings) in done:
                continue
            row = run_trial(args.env, args.budget, seed, settings)
            with open(RESULTS, "a") as file:
                file.write(json.dumps(row) + "\n")
            print(
                f"{args.env} {args.budget} seed {seed} {settings}: champion {row['champion_mean']:.1f} +- "
                f"{row['champion_std']:.1f}, held-out share {row['held_out_steps'] / row['env_steps']:.1%}, "
                f"{row['train_wall_s']:.0f} s",
                flush=True,
            )


def report(args: argparse.Namespace) -> None:
    with open(RESULTS) as file:
        rows = [json.loads(line) for line in file]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        if args.env and row["env"] != args.env:
            continue
        groups[(row["code"], row["env"], row["budget"], json.dumps(row["settings"], sort_keys=True))].append(row)
    print(
        "| code | env | budget | settings (over the GA defaults) | seeds | champion (20 ep.), mean +- s.e. "
        "| held-out share | wall (s) |"
    )
    print("|---|---|---:|---|---:|---:|---:|---:|")

    def order(group: tuple) -> tuple:
        (code, env, budget, _), runs = group
        return code, env, budget, -np.mean([r["champion_mean"] for r in runs])

    for (code, env, budget, settings), runs in sorted(groups.items(), key=order):
        means = np.array([r["champion_mean"] for r in runs])
        se = means.std(ddof=1) / np.sqrt(len(means)) if len(means) > 1 else float("nan")
        share = np.mean([r["held_out_steps"] / r["env_steps"] for r in runs])
        wall = np.mean([r["train_wall_s"] for r in runs])
        text = ", ".join(f"{k}={v}" for k, v in json.loads(settings).items()) or "defaults"
        cells = [code, env, f"{budget:,}", text, len(runs), f"{means.mean():.1f} +- {se:.1f}", f"{share:.1%}", f"{wall:.0f}"]
        print("| " + " | ".join(str(c) for c in cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    go = commands.add_parser("run", help="run the trials not in the results file yet")
    go.add_argument("--env", required=True)
    go.add_argument("--budget", type=int, required=True)
    go.add_argument("--seeds", type=int, nargs="+", default=[0])
    go.add_argument("--grid", choices=["one-at-a-time"], default=None, help="BASE, then one setting changed at a time")
    go.add_argument("--set", nargs="*", default=[], help="settings as name=json_value, over the defaults (and BASE)")
    show = commands.add_parser("report", help="table of the trials")
    show.add_argument("--env", default=None)
    args = parser.parse_args()
    run(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    main()
