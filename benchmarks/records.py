"""
What the benchmarks' reports read from a finished study run's folder (``seed_<n>/`` under
``<out>/<label>/<algorithm>``): its ``final.json`` and the origins its ``generations.csv`` records; and how their
learning-curve figures are labelled and saved.
"""

import csv
import glob
import json
import os
from typing import Any

import numpy as np

from sb3_xddpg.common.results import ORIGINS


def finished_runs(folder: str) -> dict[int, dict]:
    """:return: The ``final.json`` of every finished run in ``folder`` (``<out>/<label>/<algorithm>``), by seed"""
    runs = {}
    for path in sorted(glob.glob(os.path.join(folder, "seed_*", "final.json"))):
        with open(path) as file:
            final = json.load(file)
        runs[final["seed"]] = final
    return runs


def deployed(final: dict) -> float:
    """:return: A run's deployed 50-episode mean (SB3's algorithms, which have no deployed policy of their own,
    deploy their agent)"""
    dists = final["distributions"]
    return dists.get("deployed", dists.get("agent"))["mean"]


def cpu_per_1k(final: dict) -> float | None:
    """:return: A run's training CPU seconds per 1,000 env steps (None for a run before they were recorded)"""
    cpu = final.get("train_cpu_s")
    return 1000 * cpu / final["env_steps"] if cpu else None


def learning_curves(run_dir: str) -> dict[str, list[tuple[int, float]]]:
    """:return: A run's learning curves (``curve.csv``: 10 noise-free episodes), by member: (env steps, mean return)"""
    curves: dict[str, list[tuple[int, float]]] = {}
    with open(os.path.join(run_dir, "curve.csv"), newline="") as file:
        for point in csv.DictReader(file):
            curves.setdefault(point["member"], []).append((int(point["timesteps"]), float(point["mean"])))
    return curves


def mean_error(values: list[float]) -> str:
    """:return: ``"mean +- standard error"`` of ``values`` (nan for the error of one value)"""
    error = np.std(values, ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
    return f"{np.mean(values):.1f} +- {error:.1f}"


def _generation_rows(run_dir: str) -> list[dict[str, str]] | None:
    """:return: A run's generations.csv rows; None without the file (an algorithm without a GA) or when it predates
    the origin columns (the runs before main 9161906)"""
    path = os.path.join(run_dir, "generations.csv")
    if not os.path.exists(path):
        return None
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    return rows if rows and "injected_beaten" in rows[0] else None


def generation_origins(run_dir: str) -> dict | None:
    """
    :param run_dir: A run's folder (``seed_<n>``)
    :return: From its generations.csv (the runs of main 9161906 on): ``generations`` (how many), ``elites`` (how many
        of all generations' elites came from each origin of :data:`~sb3_xddpg.common.results.ORIGINS`),
        ``last_guided_elite`` (the last generation whose elites held a guided row; None: none did), and
        ``champion_beat`` / ``fittest_beat`` / ``duel_beat``: in how many generations the champion, the last
        generation's fittest, or the champion in the generation's duel beat the injected actor (with ``elite_pull``,
        the pulls of ``pull_target`` "champion", "elite" and "duel"; None for a run of a version before the column
        was recorded), and ``champion_below_agent`` / ``duel_below_agent``: of the first and the third, in how many
        the champion was below the agent's own curve (:func:`_pulls_below_agent`); ``guided``: the offspring rows
        guided over the run (None before the column); None as :func:`_generation_rows`
    """
    rows = _generation_rows(run_dir)
    if rows is None:
        return None
    selected = [row for row in rows if row["elites_initial"] != ""]  # a generation the budget cut selects none
    beaten = {}
    columns = (("champion", "injected_beaten"), ("fittest", "injected_beaten_by_elite"), ("duel", "injected_beaten_in_duel"))
    for key, column in columns:
        beaten[f"{key}_beat"] = sum(int(row[column]) for row in rows if row[column]) if column in rows[0] else None
    agent = learning_curves(run_dir).get("agent", [])
    duel_below = _pulls_below_agent(rows, agent, "injected_beaten_in_duel") if beaten["duel_beat"] is not None else None
    guided = [int(row["generation"]) for row in selected if int(row["elites_guided"]) > 0]
    return dict(
        generations=len(rows),
        elites={origin: sum(int(row[f"elites_{origin}"]) for row in selected) for origin in ORIGINS},
        last_guided_elite=guided[-1] if guided else None,
        champion_below_agent=_pulls_below_agent(rows, agent, "injected_beaten"),
        duel_below_agent=duel_below,
        guided=sum(int(row["guided"]) for row in rows) if "guided" in rows[0] else None,
        **beaten,
    )


def count_cell(origins: dict | None, key: str) -> str:
    """:return: A count of :func:`generation_origins` as a table cell, blank for a run that did not record it"""
    return "" if origins is None or origins[key] is None else str(origins[key])


def elite_shares(origins: dict) -> dict[str, float | None]:
    """:return: The share of the elites from each origin, from :func:`generation_origins` (None without elites)"""
    total = sum(origins["elites"].values())
    return {origin: origins["elites"][origin] / total if total else None for origin in ORIGINS}


def _pulls_below_agent(rows: list[dict[str, str]], agent: list[tuple[int, float]], column: str) -> int:
    """
    :param agent: The run's agent learning curve (:func:`learning_curves`)
    :return: Of the generations in ``rows`` in which the champion beat the injected actor by ``column``
        (``injected_beaten`` or ``injected_beaten_in_duel``: with ``elite_pull``, the pulls), in how many the
        champion's held-out mean was below the agent's last learning-curve point before the generation (10 noise-free
        episodes of the learner's actor, of which the injected actor is a copy): a pull toward a worse policy
    """
    below = 0
    for row in rows:
        if row[column] != "1":
            continue
        before = [mean for steps, mean in agent if steps <= int(row["timesteps"])]
        below += bool(before) and float(row["champion_fitness"]) < before[-1]
    return below


def save_curve_figure(fig: Any, axes: list[Any], path: str) -> None:
    """Label ``axes`` as learning curves (env steps against 10 noise-free episodes) and save ``fig`` into ``path``"""
    for ax in axes:
        ax.set_xlabel("environment steps (all counted)")
        ax.set_ylabel("mean return, 10 noise-free episodes")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"\nfigure: {path}")
