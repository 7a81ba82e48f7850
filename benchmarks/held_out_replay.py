"""
Check one ``zoo_budget.py`` run's ``champion_fitness`` against its champion: were the held-out episodes it is the
mean of played as the deployed actor plays them, and is the gap to the 50-episode measurement luck or bias?

It reruns the run in this process, into a scratch folder, and records every held-out rollout the champion rule
plays (contestants, reset seeds, returns, lengths). With one torch thread the rerun is deterministic, so it
retraces the published run: its ``curve.csv`` must match the published one, which the script checks. Then it
replays the champion's first estimate episodes (the ones it played when it was crowned) through the deployed
actor's ``predict``, measures every champion the run crowned on ``--n-crowning`` episodes against the estimate
episodes it was crowned with, and the final champion on ``--n-measure`` more episodes, from seeds of the held-out
range and from measurement seeds::

    python benchmarks/held_out_replay.py --variant XDDPG_g0_0.4.0 --seed 1

Run it from the code version that made the run (see ``zoo_budget.py``); ``--budget`` shortens the rerun (it then
compares with nothing published).
"""

import argparse
import dataclasses
import os
import tempfile
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import zoo_budget

from sb3_xddpg.common.challenges import HELD_OUT_SEEDS
from sb3_xddpg.common.search import GeneticSearch
from sb3_xddpg.study.distribution import estimate_fitness_distribution, rollout_policy
from sb3_xddpg.study.runner import run_one


def rerun(variant: str, seed: int, budget: int | None, out: str) -> tuple[GeneticSearch, list[dict[str, Any]]]:
    """:return: The trained model's search and its held-out rollouts, in the order played"""
    rollouts: list[dict[str, Any]] = []
    searches: list[GeneticSearch] = []
    original = GeneticSearch._held_out_rollout

    def recording(self: GeneticSearch, params: th.Tensor, max_steps: int | None, collect_transitions: bool) -> Any:
        evaluator = self.evaluator
        evaluate = evaluator.evaluate
        seen: dict[str, np.ndarray] = {}

        def evaluate_and_keep_seeds(population: th.Tensor, seeds: np.ndarray, *args: Any, **kwargs: Any) -> Any:
            seen["seeds"] = np.array(seeds)
            return evaluate(population, seeds, *args, **kwargs)

        evaluator.evaluate = evaluate_and_keep_seeds  # type: ignore[method-assign]
        try:
            result = original(self, params, max_steps, collect_transitions)
        finally:
            del evaluator.evaluate  # the class's method again
        if result is not None:
            rollouts.append(
                dict(
                    generation=self.generation,
                    params=params.clone(),
                    seeds=seen["seeds"],
                    returns=result.returns,
                    lengths=result.lengths,
                )
            )
        if not searches:
            searches.append(self)
        return result

    GeneticSearch._held_out_rollout = recording  # type: ignore[method-assign]
    try:
        config = zoo_budget.config(variant, [seed])
        config = dataclasses.replace(config, out=out, **({} if budget is None else dict(budget=budget)))
        run_one(config, config.algorithms[0], seed)
    finally:
        GeneticSearch._held_out_rollout = original  # type: ignore[method-assign]
    return searches[0], rollouts


def curve_rows(path: str) -> list[tuple[str, str, str]]:
    """:return: ``(timesteps, member, mean)`` of each row of a ``curve.csv``"""
    return [(row["timesteps"], row["member"], row["mean"]) for row in zoo_budget.read_csv(path)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", required=True, choices=list(zoo_budget.VARIANTS))
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--budget", type=int, default=None, help="env steps of the rerun (default: the run's)")
    parser.add_argument("--n-measure", type=int, default=100, help="episodes of each measurement of the final champion")
    parser.add_argument("--n-crowning", type=int, default=30, help="episodes of each crowned champion's measurement")
    args = parser.parse_args()
    th.set_num_threads(1)
    algorithm, label, _ = zoo_budget.VARIANTS[args.variant]
    with tempfile.TemporaryDirectory() as out:
        search, rollouts = rerun(args.variant, args.seed, args.budget, out)
        rerun_curve = curve_rows(os.path.join(out, label, algorithm, f"seed_{args.seed}", "curve.csv"))
    published = os.path.join(zoo_budget.OUT, label, algorithm, f"seed_{args.seed}", "curve.csv")
    if args.budget is None and os.path.exists(published):
        same = curve_rows(published) == rerun_curve
        print(f"rerun's curve.csv {'matches' if same else 'DIFFERS FROM'} {published}")

    print("\ngeneration  mean return of each row: the challengers, then the champion's trial and estimate rows")
    print("            (a rollout of one row is the confirmation a challenger that won plays)")
    for rollout in rollouts:
        means = ", ".join(f"{m:.1f}" for m in rollout["returns"].mean(axis=1))
        print(f"{rollout['generation']:10d}  {means}")

    champion = search.champion.params
    deployed = search.individual(champion, "cpu")
    # The confirmation that crowned the champion: the last one-row held-out rollout of exactly its parameters.
    crowning = [r for r in rollouts if len(r["params"]) == 1 and th.equal(r["params"][0], champion)][-1]
    env_fn = lambda: gym.make(zoo_budget.ENV_ID)  # noqa: E731
    replayed, lengths = rollout_policy(deployed, env_fn, crowning["seeds"][0])
    print(
        f"\nchampion crowned in generation {crowning['generation']}; champion_fitness {float(search.champion.fitness):.1f} "
        f"over {len(search.champion.returns)} episodes"
    )
    print(
        f"  its first estimate episodes, as played: {np.round(crowning['returns'][0], 1)} (lengths {crowning['lengths'][0]})"
    )
    print(f"  replayed through predict():             {np.round(replayed, 1)} (lengths {lengths})")
    # Every crowning's estimate episodes against its champion's mean: a bias of the rule would show in their mean gap.
    print(f"\nevery confirmation (the estimate episodes a new champion starts with) against {args.n_crowning} episodes")
    gaps = []
    for rollout in rollouts:
        if len(rollout["params"]) != 1:
            continue
        individual = search.individual(rollout["params"][0], "cpu")
        mean = estimate_fitness_distribution(
            individual, zoo_budget.ENV_ID, args.n_crowning, seed=777 + rollout["generation"]
        ).mean
        estimate = rollout["returns"][0].mean()
        gaps.append(estimate - mean)
        print(f"  generation {rollout['generation']:3d}: {estimate:7.1f} against {mean:7.1f}, gap {gaps[-1]:+7.1f}")
    print(f"  mean gap {np.mean(gaps):+.1f} +- {np.std(gaps) / np.sqrt(len(gaps)):.1f} (standard error) over {len(gaps)}")
    print(f"\nthe final champion on {args.n_measure} more episodes")
    held_out_seeds = np.random.default_rng(args.seed).integers(*HELD_OUT_SEEDS, size=args.n_measure)
    on_held_out, _ = rollout_policy(deployed, env_fn, held_out_seeds)
    measured = estimate_fitness_distribution(deployed, zoo_budget.ENV_ID, args.n_measure, seed=12_345 + args.seed)
    for name, returns in (("held-out range", on_held_out), ("measurement seeds", np.asarray(measured.returns))):
        print(
            f"  {args.n_measure} episodes, {name:17s}: {returns.mean():7.1f} +- {returns.std():5.1f} "
            f"(standard error {returns.std() / np.sqrt(len(returns)):.1f}), share above 150: {(returns > 150).mean():.2f}"
        )


if __name__ == "__main__":
    main()
