"""
How far a GA's reported champion fitness is from the champion's true mean, for the held-out champion rule (the
default) and the best-in-history rule (``champion_eval_episodes=0``), side by side on the same seeds.

The setting of the champion benchmark: GA with its defaults on LunarLanderContinuous-v3, 100k environment steps. For each seed
and rule it prints ``champion_fitness``, the champion's 50-episode mean on fresh measurement seeds, their gap,
and the held-out episodes' share of the environment steps (extra steps over the selection evaluations)::

    python benchmarks/champion_bias.py --seeds 0 1 2 --budget 100000 --out benchmarks/results/champion_bias.json

Goal: a mean gap of at most 10 at no more than 25% extra environment steps (the best-in-history rule's gap was +89).

Without ``--crn`` the GA runs with ``common_random_numbers=False`` (every individual plays its own start states,
the rule before sb3-xddpg 0.4); ``--crn`` runs the same rules with ``common_random_numbers=True`` (the default
since 0.4: every individual of a generation plays the same start states, so their fitness differences are not
differences of luck), to measure whether the champion gets better (``mean measured``). The first 10 ``crn`` rows
of ``champion_bias_0.3.0.json`` came from a prototype subclass of 0.3.0's GA (commit 8ca642e) that drew its seeds
differently but applied the same rule::

    python benchmarks/champion_bias.py --seeds 0 1 2 3 4 5 6 7 8 9 --rules 3 --crn \\
        --out benchmarks/results/champion_bias_0.3.0.json
"""

import argparse
import json
import os
import time

import numpy as np
import torch as th

from sb3_xddpg import GA
from sb3_xddpg.study.distribution import estimate_fitness_distribution

# Measurement episodes are reset from seeds drawn with this seed plus the run's: none is a training seed.
MEASURE_SEED = 2_000_003


def run(env_id: str, budget: int, seed: int, champion_eval_episodes: int, n_measure: int, crn: bool) -> dict:
    model = GA(
        "MlpPolicy",
        env_id,
        champion_eval_episodes=champion_eval_episodes,
        common_random_numbers=crn,
        seed=seed,
        device="cpu",
    )
    held_out_steps = []
    finish = model.finish_generation

    def counting_finish(*args, **kwargs):
        result = finish(*args, **kwargs)
        held_out_steps.append(sum(r.n_steps for r in result.held_out))
        return result

    model.finish_generation = counting_finish  # type: ignore[method-assign]
    start = time.perf_counter()
    model.learn(budget)
    train_s = time.perf_counter() - start
    measured = estimate_fitness_distribution(model.champion, env_id, n_measure, seed=MEASURE_SEED + seed)
    held_out = int(sum(held_out_steps))
    return dict(
        seed=seed,
        champion_eval_episodes=champion_eval_episodes,
        crn=crn,
        env_steps=int(model.num_timesteps),
        generations=int(model.generation),
        held_out_steps=held_out,
        extra_steps=held_out / max(1, model.num_timesteps - held_out),
        champion_fitness=float(model.champion_fitness),
        champion_fitness_episodes=len(model.champion_returns),
        champion_generation=int(model.champion_generation),
        measured_mean=measured.mean,
        measured_std=measured.std,
        gap=float(model.champion_fitness) - measured.mean,
        train_s=train_s,
    )


def same_arm(row: dict, rule: int, crn: bool, budget: int, env: str) -> bool:
    """:return: Whether ``row`` was run with this rule, selection seeding, budget and env (older rows had no crn)"""
    same_setting = row["budget"] == budget and row["env"] == env
    return same_setting and row["champion_eval_episodes"] == rule and row.get("crn", False) == crn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    parser.add_argument("--env", default="LunarLanderContinuous-v3")
    parser.add_argument("--budget", type=int, default=100_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--rules", type=int, nargs="+", default=[3, 0], help="champion_eval_episodes values (0: best in history)"
    )
    parser.add_argument("--crn", action="store_true", help="common random numbers in selection (see above)")
    parser.add_argument("--n-measure", type=int, default=50, help="measurement episodes of each champion")
    parser.add_argument("--out", default=None, help="JSON file the rows are appended to as they come")
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    if args.out and os.path.exists(args.out):
        with open(args.out) as file:
            rows = json.load(file)
    for seed in args.seeds:
        for rule in args.rules:
            if any(same_arm(r, rule, args.crn, args.budget, args.env) and r["seed"] == seed for r in rows):
                continue
            row = dict(run(args.env, args.budget, seed, rule, args.n_measure, args.crn), env=args.env, budget=args.budget)
            rows.append(row)
            arm = f"champion_eval_episodes={rule}{' crn' if args.crn else ''}"
            print(
                f"seed {seed} {arm}: champion_fitness {row['champion_fitness']:.1f} "
                f"({row['champion_fitness_episodes']} episodes), measured {row['measured_mean']:.1f} +- "
                f"{row['measured_std']:.1f}, gap {row['gap']:+.1f}, extra steps {100 * row['extra_steps']:.1f}%, "
                f"{row['env_steps']} env steps, {row['generations']} generations, {row['train_s']:.0f} s",
                flush=True,
            )
            if args.out:
                os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
                with open(args.out, "w") as file:
                    json.dump(rows, file, indent=1)
    print("\nrule                            seeds  mean gap  mean |gap|  extra steps  mean measured")
    for rule, crn in [(rule, crn) for crn in (False, True) for rule in args.rules]:
        mine = [r for r in rows if same_arm(r, rule, crn, args.budget, args.env)]
        if not mine:
            continue
        name = ("best in history (0)" if rule == 0 else f"held-out ({rule} episodes)") + (", crn" if crn else "")
        gaps = np.array([r["gap"] for r in mine])
        print(
            f"{name:31s} {len(mine):5d}  {gaps.mean():+8.1f}  {np.abs(gaps).mean():10.1f}  "
            f"{100 * np.mean([r['extra_steps'] for r in mine]):10.1f}%  {np.mean([r['measured_mean'] for r in mine]):13.1f}"
        )


if __name__ == "__main__":
    main()
