"""
The Gradient Bias issue's proof, read from the runs that benchmarks/zoo_budget.py (LunarLanderContinuous-v3 at 300k)
and benchmarks/swimmer_1m.py (Swimmer-v5 at 1M) made: XDDPG and XTD3 with the bridges of the defaults
(``XDDPG_adaptive``, ``XTD3_adaptive``) beside the first defaults' bridges (``XDDPG_bridges``, ``XTD3_bridges``), the
same hybrids without bridges (the 0.6 proof runs) and the halves alone, side by side at the same budget::

    python benchmarks/proof.py          # markdown: one row per run, one per variant, then the issue's goals
    python benchmarks/proof.py --figure docs/figures/proof_curves.png   # and the learning curves, mean over seeds

A run's row gives its deployed, agent and champion 50-episode means, the deployed policy's origin, the mean of its
agent's and its champion's learning curves, the share of env steps the GA evaluated, the learner's updates, the
training wall and CPU time, and, for the runs whose generations.csv records them, the share of the elites from each
origin, the last generation whose elites held a guided row, the generations in which the champion beat the injected
actor (with ``elite_pull``: the pulls) and of those, the ones in which the champion was below the agent's last
learning-curve point (a pull toward a worse policy). The goals are checked on the finished runs; a goal over seeds
still running says how many it has.
"""

import argparse
import os
from dataclasses import dataclass
from types import ModuleType

import numpy as np
import swimmer_1m
import zoo_budget
from records import (
    count_cell,
    cpu_per_1k,
    deployed,
    elite_shares,
    finished_runs,
    generation_origins,
    learning_curves,
    mean_error,
    save_curve_figure,
)
from zoo_budget import curve_mean

from sb3_xddpg.common.results import ORIGINS


@dataclass(frozen=True)
class Proved:
    """A variant whose goals the proof checks: its name, the seeds the issue asks of it, and the variant that is the
    same hybrid without the bridges (the CPU goal's baseline)"""

    variant: str
    seeds: int
    without_bridges: str


@dataclass(frozen=True)
class ProofEnv:
    """An env of the proof: the benchmark that runs it, its budget, the variants shown (in order), and the proof's
    X-DDPG and X-TD3 variants (the defaults)"""

    module: ModuleType
    budget: int
    variants: tuple[str, ...]
    xddpg: Proved
    xtd3: Proved

    @property
    def proved(self) -> tuple[Proved, Proved]:
        """:return: The variants whose goals the proof checks"""
        return self.xddpg, self.xtd3


ENVS = {
    "LunarLander 300k": ProofEnv(
        zoo_budget,
        zoo_budget.ZOO_DDPG["budget"],
        ("XDDPG_adaptive", "XTD3_adaptive", "XDDPG_bridges", "XTD3_bridges", "XDDPG_0.6", "XTD3_0.6", "DDPG", "TD3"),
        xddpg=Proved("XDDPG_adaptive", 5, "XDDPG_0.6"),
        xtd3=Proved("XTD3_adaptive", 2, "XTD3_0.6"),
    ),
    "Swimmer 1M": ProofEnv(
        swimmer_1m,
        swimmer_1m.ZOO_SWIMMER["budget"],
        ("XDDPG_adaptive", "XTD3_adaptive", "XDDPG_bridges", "XTD3_bridges", "XDDPG", "XTD3", "GA", "DDPG", "TD3"),
        xddpg=Proved("XDDPG_adaptive", 3, "XDDPG"),
        xtd3=Proved("XTD3_adaptive", 3, "XTD3"),
    ),
}
# env: (the deployed mean over seeds X-DDPG with the bridges is to reach, the moonshot)
TARGETS = {"LunarLander 300k": (250, 270), "Swimmer 1M": (350, 360)}


def _folder(module: ModuleType, variant: str) -> str:
    algorithm, label, _ = module.VARIANTS[variant]
    return os.path.join(module.OUT, label, algorithm)


def runs(env: str, variant: str) -> dict[int, dict]:
    """:return: The finished runs of a variant of an env of :data:`ENVS`, by seed"""
    return finished_runs(_folder(ENVS[env].module, variant))


def _f(value: float | None, digits: int = 1) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def run_table() -> None:
    elites = " | ".join(f"elites {origin}" for origin in ORIGINS)
    print(
        "| env | variant | seed | deployed | agent | champion | deployed origin | curve mean (agent / champion) "
        f"| GA share | updates | train wall s | train CPU s / 1k steps | generations | {elites} | last guided elite "
        "| champion beat it | it below the agent's curve | champion beat it in the duel | it below the agent's curve "
        "| guided rows |"
    )
    print("|---|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|" + "---:|" * len(ORIGINS) + "---:|" * 6)
    for env, proof in ENVS.items():
        for variant in proof.variants:
            for seed, final in runs(env, variant).items():
                run_dir = os.path.join(_folder(proof.module, variant), f"seed_{seed}")
                dists = final["distributions"]
                curves = {member: curve_mean(curve) for member, curve in learning_curves(run_dir).items()}
                origins = generation_origins(run_dir)
                shares = elite_shares(origins).values() if origins else [None] * len(ORIGINS)
                cells = [
                    env,
                    variant,
                    seed,
                    _f(deployed(final)),
                    *(_f(dists[member]["mean"]) if member in dists else "" for member in ("agent", "champion")),
                    final.get("champion_origin", ""),
                    " / ".join(_f(curves[m]) for m in ("agent", "champion") if m in curves),
                    f"{final['eval_steps'] / final['env_steps']:.0%}" if "eval_steps" in final else "",
                    final.get("gradient_steps", ""),
                    f"{final['train_wall_s']:.0f}",
                    _f(cpu_per_1k(final), 2),
                    final.get("generations") or "",
                    *("" if share is None else f"{share:.0%}" for share in shares),
                    origins["last_guided_elite"] if origins and origins["last_guided_elite"] is not None else "",
                    f"{origins['champion_beat']}" if origins else "",
                    f"{origins['champion_below_agent']}" if origins else "",
                    *(count_cell(origins, key) for key in ("duel_beat", "duel_below_agent", "guided")),
                ]
                print("| " + " | ".join(str(c) for c in cells) + " |")


def variant_table() -> None:
    print("\n| env | variant | seeds | deployed mean +- s.e. | agent mean | updates mean | train CPU s / 1k steps |")
    print("|---|---|---|---:|---:|---:|---:|")
    for env, proof in ENVS.items():
        for variant in proof.variants:
            finals = runs(env, variant)
            if not finals:
                continue
            cpu = [c for c in map(cpu_per_1k, finals.values()) if c is not None]
            updates = [f["gradient_steps"] for f in finals.values() if "gradient_steps" in f]
            agents = [f["distributions"]["agent"]["mean"] for f in finals.values() if "agent" in f["distributions"]]
            cells = [
                env,
                variant,
                " ".join(map(str, finals)),
                mean_error([deployed(f) for f in finals.values()]),
                _f(np.mean(agents)) if agents else "",
                f"{np.mean(updates):,.0f}" if updates else "",
                _f(float(np.mean(cpu)), 2) if cpu else "",
            ]
            print("| " + " | ".join(str(c) for c in cells) + " |")


def _status(met: bool, have: int, want: int, per_seed: bool = False) -> str:
    """:return: A goal's status; a goal on every seed (``per_seed``) that one seed failed is not met, however many
    seeds are still to come"""
    verdict = "met" if met else "not met"
    return verdict if have >= want or (per_seed and not met) else f"{verdict} so far ({have} of {want} seeds)"


def _mean(env: str, variant: str) -> float | None:
    finals = runs(env, variant)
    return float(np.mean([deployed(f) for f in finals.values()])) if finals else None


def _side_by_side(env: str, mean: float, scores: dict[int, float]) -> list[tuple[str, str, bool, bool]]:
    """:return: An env's goals against the halves alone, as (goal, measured, met, whether it is a goal on every seed),
    for X-DDPG's deployed scores"""
    if env == "LunarLander 300k":
        sides = {name: _mean(env, name) for name in ("DDPG", "TD3")}
        side = ", ".join(f"{name} {value:.1f}" for name, value in sides.items() if value is not None)
        above = all(value is None or mean > value for value in sides.values())
        low = min(scores.values())
        return [
            ("above SB3 DDPG and TD3", f"{mean:.1f} against {side}", above, False),
            ("no seed below 150", f"lowest {low:.1f}", low >= 150, True),
        ]
    ga = runs(env, "GA")
    pairs = [(seed, score, deployed(ga[seed])) for seed, score in scores.items() if seed in ga]
    measured = ", ".join(f"seed {seed}: {mine:.1f} against {alone:.1f}" for seed, mine, alone in pairs)
    return [("at least the GA alone on every seed", measured, all(mine >= alone for _, mine, alone in pairs), True)]


def _cpu_goal(env: str, proved: Proved) -> tuple[str, str, str] | None:
    """:return: The CPU goal of a proof variant against the same hybrid without bridges (None before both ran)"""
    variant, baseline = proved.variant, proved.without_bridges
    with_, without = runs(env, variant), runs(env, baseline)
    cpu, base = [cpu_per_1k(f) for f in with_.values()], [cpu_per_1k(f) for f in without.values()]
    if not (with_ and all(cpu) and base and all(base)):
        return None
    ratio = np.mean(cpu) / np.mean(base)
    updates = np.mean([f["gradient_steps"] for f in with_.values()]) / np.mean([f["gradient_steps"] for f in without.values()])
    return (
        f"{env} {variant}: CPU per env step at most 1.5x {baseline}'s",
        f"{ratio:.2f}x (updates {updates:.2f}x; runs under different loads)",
        _status(bool(ratio <= 1.5), len(with_), proved.seeds),
    )


def goals() -> list[tuple[str, str, str]]:
    """:return: The issue's goals as (goal, measured, status), on the proof runs finished so far"""
    rows: list[tuple[str, str, str]] = []
    for env, proof in ENVS.items():
        rows += [(f"{env} {p.variant}", "no finished run", "open") for p in proof.proved if not runs(env, p.variant)]
        scores = {seed: deployed(final) for seed, final in runs(env, proof.xddpg.variant).items()}
        if scores:
            mean = float(np.mean(list(scores.values())))
            target, moonshot = TARGETS[env]
            checks = [
                (f"X-DDPG's deployed mean >= {target}", f"{mean:.1f}", mean >= target, False),
                (f"moonshot, a deployed mean >= {moonshot}", f"{mean:.1f}", mean >= moonshot, False),
                *_side_by_side(env, mean, scores),
            ]
            have, want = len(scores), proof.xddpg.seeds
            rows += [
                (f"{env}: {goal}", measured, _status(met, have, want, per_seed)) for goal, measured, met, per_seed in checks
            ]
        xddpg, xtd3 = _mean(env, proof.xddpg.variant), _mean(env, proof.xtd3.variant)
        if xddpg is not None and xtd3 is not None:
            status = _status(xtd3 >= xddpg, len(runs(env, proof.xtd3.variant)), proof.xtd3.seeds)
            rows.append((f"{env}: XTD3 at least X-DDPG", f"{xtd3:.1f} against {xddpg:.1f}", status))
        rows += [row for row in (_cpu_goal(env, proved) for proved in proof.proved) if row]
    return rows


def draw(path: str) -> None:
    """Draw each env's learning curves (agent solid, champion dashed), the mean over each variant's seeds"""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ENVS), figsize=(12, 4.5))
    for ax, (env, proof) in zip(axes, ENVS.items(), strict=True):
        grid = np.linspace(0, proof.budget, 61)
        for color, variant in enumerate(proof.variants):
            folder = _folder(proof.module, variant)
            seeds = [learning_curves(os.path.join(folder, f"seed_{seed}")) for seed in runs(env, variant)]
            for member, style in (("agent", "-"), ("champion", "--")):
                curves = [curve[member] for curve in seeds if member in curve]
                if not curves:
                    continue
                values = np.array([np.interp(grid, *zip(*curve, strict=True)) for curve in curves])
                label = f"{variant} {member} ({len(curves)})"
                ax.plot(grid, values.mean(axis=0), style, color=f"C{color}", label=label)
        ax.set_title(f"{env}, mean over seeds")
        ax.legend(fontsize=6, loc="upper left")
    save_curve_figure(fig, list(axes), path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    parser.add_argument("--figure", help="also draw the learning curves into this file")
    args = parser.parse_args()
    run_table()
    variant_table()
    print("\n| goal | measured | status |")
    print("|---|---|---|")
    for row in goals():
        print("| " + " | ".join(row) + " |")
    if args.figure:
        draw(args.figure)


if __name__ == "__main__":
    main()
