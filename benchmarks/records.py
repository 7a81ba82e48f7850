"""
What the benchmarks' reports read from a finished study run's folder (``seed_<n>/`` under
``<out>/<label>/<algorithm>``): its ``final.json`` and the origins its ``generations.csv`` records.
"""

import csv
import glob
import json
import os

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


def generation_origins(run_dir: str) -> dict | None:
    """
    :param run_dir: A run's folder (``seed_<n>``)
    :return: From its generations.csv (the runs of main 9161906 on): ``generations`` (how many), ``elites`` (how many
        of all generations' elites came from each origin of :data:`~sb3_xddpg.common.results.ORIGINS`), and
        ``champion_beat`` / ``fittest_beat``: in how many generations the champion, or the last generation's
        fittest, beat the injected actor (with ``elite_pull``, the pulls of ``pull_target`` "champion" and "elite";
        None for a run of a version before the latter was recorded); None for a run without a generations.csv (an
        algorithm without a GA) or whose generations.csv predates those columns
    """
    path = os.path.join(run_dir, "generations.csv")
    if not os.path.exists(path):
        return None
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    if not rows or "injected_beaten" not in rows[0]:
        return None
    selected = [row for row in rows if row["elites_initial"] != ""]  # a generation the budget cut selects none
    beaten = {}
    for key, column in (("champion_beat", "injected_beaten"), ("fittest_beat", "injected_beaten_by_elite")):
        beaten[key] = sum(int(row[column]) for row in rows if row[column]) if column in rows[0] else None
    return dict(
        generations=len(rows),
        elites={origin: sum(int(row[f"elites_{origin}"]) for row in selected) for origin in ORIGINS},
        **beaten,
    )


def elite_shares(origins: dict) -> dict[str, float | None]:
    """:return: The share of the elites from each origin, from :func:`generation_origins` (None without elites)"""
    total = sum(origins["elites"].values())
    return {origin: origins["elites"][origin] / total if total else None for origin in ORIGINS}
