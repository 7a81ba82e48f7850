"""
The results tables of the README and of each algorithm's page, made from the published runs' files (the
``final.json`` of every run under ``docs/study_*/``), with the code's state each folder was made with and the command
that reruns it with today's code (``python -m sb3_xddpg.study rerun``)::

    python benchmarks/tables.py            # print every table
    python benchmarks/tables.py --write    # write them into the pages, between their markers
    python benchmarks/tables.py --check    # exit 1 if a page does not hold what this script makes

A page holds a table between ``<!-- tables.py:NAME -->`` and ``<!-- tables.py:end -->``; nothing else of the page is
touched. ``tests/test_tables.py`` runs ``--check``'s comparison, so a page cannot drift from the runs.
"""

import argparse
import glob
import json
import os
import re
import sys
from dataclasses import dataclass

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass(frozen=True)
class Published:
    """
    A published folder of runs (``docs/<folder>/<algorithm>/seed_<n>``).

    :param folder: Under ``docs/``
    :param env: The env, as the tables name it
    :param budget: The env steps of each run, as the tables name them
    :param stage: The code's state the runs were made with (:data:`sb3_xddpg.study.rerun.STAGES`): what ``rerun
        --as-of`` takes for its ``config.json``, which predates ``as_of``
    :param commits: The commits that added the folder's results (first and last)
    :param settings: What the runs' settings were, in words
    :param genetic: What the population's settings were (GA, XDDPG, XTD3), in words
    """

    folder: str
    env: str
    budget: str
    stage: str
    commits: str
    settings: str
    genetic: str = ""

    def described(self, algorithm: str) -> str:
        """:return: The settings of the folder's runs of ``algorithm``, in words"""
        has_population = algorithm in ("GA", "XDDPG", "XTD3") and self.genetic
        return f"{self.settings}, {self.genetic}" if has_population else self.settings

    def runs(self, algorithm: str) -> list[dict]:
        """:return: The ``final.json`` of each finished run of ``algorithm`` in the folder, by seed"""
        paths = glob.glob(os.path.join(ROOT, "docs", self.folder, algorithm, "seed_*", "final.json"))
        finals = []
        for path in paths:
            with open(path) as file:
                finals.append(json.load(file))
        return sorted(finals, key=lambda final: final["seed"])

    def rerun(self, algorithm: str) -> str:
        """:return: The command that trains the folder's runs of ``algorithm`` again with today's code"""
        return f"python -m sb3_xddpg.study rerun docs/{self.folder}/{algorithm} --as-of {self.stage} --out rerun"


THIRTY_K = "[64, 64], the study's 30k settings (docs/results.md, What was run)"
ZOO_LUNAR = "the zoo's DDPG settings (benchmarks/zoo_budget.py)"
ZOO_SWIMMER = "the zoo's Swimmer settings (benchmarks/swimmer_1m.py)"
GA_06 = "the 0.6 GA"
PUBLISHED = {
    "30k LunarLander": Published(
        "study_data/LunarLanderContinuous-v3", "LunarLanderContinuous-v3", "30k", "0.1.0", "12a8e6c-a648512", THIRTY_K
    ),
    "30k Swimmer": Published("study_data/Swimmer-v5", "Swimmer-v5", "30k", "0.1.0", "12a8e6c-a648512", THIRTY_K),
    "30k Swimmer gamma": Published(
        "study_data/Swimmer-v5_gamma0.9999", "Swimmer-v5, gamma 0.9999", "30k", "0.1.0", "a648512", THIRTY_K
    ),
    "300k zoo": Published(
        "study_300k/LunarLanderContinuous-v3", "LunarLanderContinuous-v3", "300k", "0.4.0", "5b47065-f2617cf", ZOO_LUNAR
    ),
    "300k g1": Published(
        "study_300k/LunarLanderContinuous-v3_g1",
        "LunarLanderContinuous-v3",
        "300k",
        "0.2.0",
        "882cab9-7d42c95",
        ZOO_LUNAR,
        genetic="genetic_updates_per_step=1",
    ),
    "300k g0.3": Published(
        "study_300k/LunarLanderContinuous-v3_g0.3",
        "LunarLanderContinuous-v3",
        "300k",
        "0.2.0",
        "8372717",
        ZOO_LUNAR,
        genetic="genetic_updates_per_step=0.3",
    ),
    "300k g0": Published(
        "study_300k/LunarLanderContinuous-v3_g0",
        "LunarLanderContinuous-v3",
        "300k",
        "0.2.0",
        "6786f22-76ea682",
        ZOO_LUNAR,
        genetic="genetic_updates_per_step=0",
    ),
    "300k g0 0.3.0": Published(
        "study_300k/LunarLanderContinuous-v3_g0_0.3.0",
        "LunarLanderContinuous-v3",
        "300k",
        "0.3.0",
        "71cd85b-0da3390",
        ZOO_LUNAR,
        genetic="genetic_updates_per_step=0",
    ),
    "300k g0 0.4.0": Published(
        "study_300k/LunarLanderContinuous-v3_g0_0.4.0",
        "LunarLanderContinuous-v3",
        "300k",
        "0.4.0",
        "5fa2453-3ac8886",
        ZOO_LUNAR,
        genetic="genetic_updates_per_step=0, common random numbers",
    ),
    "300k 0.6": Published(
        "study_300k/LunarLanderContinuous-v3_0.6",
        "LunarLanderContinuous-v3",
        "300k",
        "0.6.0.dev0",
        "2653d14-c506ff9",
        ZOO_LUNAR,
        genetic=f"{GA_06}, no bridges",
    ),
    "300k bridges": Published(
        "study_300k/LunarLanderContinuous-v3_bridges",
        "LunarLanderContinuous-v3",
        "300k",
        "0.6.0.dev0+e85ca39",
        "65b383b-8992533",
        ZOO_LUNAR,
        genetic=f"{GA_06}, the first bridges (guided_patience=0, pull_target='champion')",
    ),
    "300k adaptive": Published(
        "study_300k/LunarLanderContinuous-v3_adaptive",
        "LunarLanderContinuous-v3",
        "300k",
        "0.6.0.dev0+ffde789",
        "71b98a6-91eb878",
        ZOO_LUNAR,
        genetic="the 0.6 defaults (the adaptive bridges)",
    ),
    "1M": Published(
        "study_swimmer_1m/Swimmer-v5",
        "Swimmer-v5",
        "1M",
        "0.6.0.dev0",
        "ae50368-3295ce7",
        ZOO_SWIMMER,
        genetic=f"{GA_06}, no bridges",
    ),
    "1M bridges": Published(
        "study_swimmer_1m/Swimmer-v5_bridges",
        "Swimmer-v5",
        "1M",
        "0.6.0.dev0+e85ca39",
        "599af54",
        ZOO_SWIMMER,
        genetic=f"{GA_06}, the first bridges",
    ),
    "1M adaptive": Published(
        "study_swimmer_1m/Swimmer-v5_adaptive",
        "Swimmer-v5",
        "1M",
        "0.6.0.dev0+e85ca39",
        "c4bd8f9-9c91581",
        ZOO_SWIMMER,
        genetic="the 0.6 defaults (the adaptive bridges, written out)",
    ),
}
"""The folders the tables read. The stages of the other published folders, which only docs/results.md reads, are in
:data:`OTHER_STAGES`."""

OTHER_STAGES = {
    **{f"study_bridges/{label}": "0.6.0.dev0" for label in (
        "LunarLanderContinuous-v3_300k_both", "LunarLanderContinuous-v3_300k_both_elite",
        "LunarLanderContinuous-v3_300k_both_trial", "LunarLanderContinuous-v3_300k_guided",
        "LunarLanderContinuous-v3_300k_screen", "LunarLanderContinuous-v3_both_trial", "LunarLanderContinuous-v3_none",
        "Swimmer-v5_alone", "Swimmer-v5_both", "Swimmer-v5_both_elite", "Swimmer-v5_both_trial", "Swimmer-v5_guided",
        "Swimmer-v5_none",
    )},
    "study_bridges/LunarLanderContinuous-v3_300k_adaptive": "0.6.0.dev0+e85ca39",
    "study_bridges/Swimmer-v5_adaptive": "0.6.0.dev0+e85ca39",
    **{f"study_allocation/{env}/{variant}": "0.6.0.dev0" for env in ("LunarLanderContinuous-v3", "Swimmer-v5")
       for variant in ("fixed", "follow")},
    **{f"study_update_rate/{label}": "0.6.0.dev0" for label in (
        "LunarLanderContinuous-v3_g0.5", "LunarLanderContinuous-v3_g1", "Swimmer-v5_g0", "Swimmer-v5_g1",
    )},
    "study_halfcheetah_300k/HalfCheetah-v5": "0.6.0.dev0+ffde789",
    **{f"study_halfcheetah_300k/HalfCheetah-v5_XTD3_{variant}_100k": "0.6.0.dev0+ffde789"
       for variant in ("all", "horizon", "horizon_g0", "horizon_1x", "wait_g0")},
    "study_300k/LunarLanderContinuous-v3_horizon_100k": "0.6.0.dev0+ffde789",
}  # fmt: skip
"""The stage of every other published folder (under ``docs/``), for ``rerun --as-of``."""


def published_stages() -> dict[str, str]:
    """:return: The stage of every published folder under ``docs/``, by folder"""
    return {**{published.folder: published.stage for published in PUBLISHED.values()}, **OTHER_STAGES}


def member_means(published: Published, algorithm: str, member: str) -> list[float]:
    """:return: The 50-episode (20 on Swimmer at 30k) mean of ``member`` in each run of the folder"""
    return [final["distributions"][member]["mean"] for final in published.runs(algorithm)]


def over_seeds(values: list[float]) -> str:
    """:return: ``mean +- std over seeds`` (ddof 0), as the 30k study's table gives them"""
    return f"{np.mean(values):.1f} +- {np.std(values):.1f}"


def over_runs(values: list[float]) -> str:
    """:return: ``mean (n runs)``, as the zoo-budget tables give them"""
    return f"{np.mean(values):.1f} ({len(values)} run{'s' if len(values) > 1 else ''})"


def cell(key: str, algorithm: str, member: str) -> str:
    """:return: One README cell: ``member`` of ``algorithm`` over the runs of the folder ``key``"""
    published = PUBLISHED[key]
    values = member_means(published, algorithm, member)
    if not values:
        raise ValueError(f"docs/{published.folder}/{algorithm} holds no finished run")
    return over_seeds(values) if published.budget == "30k" else over_runs(values)


# README rows: (label, {column: (folder key, algorithm, member)}); a column without an entry is blank.
COLUMNS = ("LunarLanderContinuous-v3, 30k", "Swimmer-v5, 30k", "LunarLanderContinuous-v3, 300k", "Swimmer-v5, 1M")
README_ROWS = (
    ("X-DDPG, `model.champion` (deployed)", ("30k LunarLander", "XDDPG", "champion"), ("30k Swimmer", "XDDPG", "champion"),
     ("300k adaptive", "XDDPG", "deployed"), ("1M adaptive", "XDDPG", "deployed")),
    ("X-DDPG, DDPG agent", ("30k LunarLander", "XDDPG", "agent"), ("30k Swimmer", "XDDPG", "agent"),
     ("300k adaptive", "XDDPG", "agent"), ("1M adaptive", "XDDPG", "agent")),
    ("X-DDPG without the bridges, deployed", None, None, ("300k 0.6", "XDDPG", "deployed"), ("1M", "XDDPG", "deployed")),
    ("X-TD3, `model.champion` (deployed)", None, None, ("300k adaptive", "XTD3", "deployed"),
     ("1M adaptive", "XTD3", "deployed")),
    ("X-TD3 without the bridges, deployed", None, None, ("300k 0.6", "XTD3", "deployed"), ("1M", "XTD3", "deployed")),
    ("GA, champion", ("30k LunarLander", "GA", "champion"), ("30k Swimmer", "GA", "champion"), None,
     ("1M", "GA", "deployed")),
    ("AE-DDPG", ("30k LunarLander", "AEDDPG", "agent"), ("30k Swimmer", "AEDDPG", "agent"), ("300k zoo", "AEDDPG", "agent"),
     None),
    ("SB3 DDPG", ("30k LunarLander", "DDPG", "agent"), ("30k Swimmer", "DDPG", "agent"), ("300k zoo", "DDPG", "agent"),
     ("1M", "DDPG", "agent")),
    ("SB3 TD3", None, None, ("300k zoo", "TD3", "agent"), ("1M", "TD3", "agent")),
    ("sb3-contrib ARS", ("30k LunarLander", "ARS", "agent"), ("30k Swimmer", "ARS", "agent"), None, None),
)  # fmt: skip


def readme_table() -> str:
    """:return: The README's results table: one row per method, one column per env and budget"""
    lines = [f"| algorithm | {' | '.join(COLUMNS)} |", "| --- |" + " ---: |" * len(COLUMNS)]
    for label, *cells in README_ROWS:
        lines.append(f"| {label} | " + " | ".join("" if c is None else cell(*c) for c in cells) + " |")
    return "\n".join(lines)


# The rows of each algorithm's page: (folder key, algorithm, variant label), in order.
PAGE_ROWS = {
    "xddpg": (
        ("30k LunarLander", "XDDPG", "the 30k study"),
        ("30k Swimmer", "XDDPG", "the 30k study"),
        ("30k Swimmer gamma", "XDDPG", "the 30k study"),
        ("300k g1", "XDDPG", "g = 1"),
        ("300k g0.3", "XDDPG", "g = 0.3"),
        ("300k g0", "XDDPG", "g = 0"),
        ("300k g0 0.3.0", "XDDPG", "g = 0 (0.3.0)"),
        ("300k g0 0.4.0", "XDDPG", "g = 0 (0.4.0)"),
        ("300k 0.6", "XDDPG", "0.6, no bridges"),
        ("300k bridges", "XDDPG", "0.6, the first bridges"),
        ("300k adaptive", "XDDPG", "0.6 defaults"),
        ("1M", "XDDPG", "0.6, no bridges"),
        ("1M bridges", "XDDPG", "0.6, the first bridges"),
        ("1M adaptive", "XDDPG", "0.6 defaults"),
    ),
    "xtd3": (
        ("300k 0.6", "XTD3", "0.6, no bridges"),
        ("300k bridges", "XTD3", "0.6, the first bridges"),
        ("300k adaptive", "XTD3", "0.6 defaults"),
        ("300k zoo", "TD3", "SB3 TD3, beside it"),
        ("1M", "XTD3", "0.6, no bridges"),
        ("1M adaptive", "XTD3", "0.6 defaults"),
        ("1M", "TD3", "SB3 TD3, beside it"),
    ),
    "ga": (
        ("30k LunarLander", "GA", "the 30k study"),
        ("30k Swimmer", "GA", "the 30k study"),
        ("1M", "GA", "0.6 defaults"),
    ),
    "aeddpg": (
        ("30k LunarLander", "AEDDPG", "the 30k study"),
        ("30k Swimmer", "AEDDPG", "the 30k study"),
        ("30k Swimmer gamma", "AEDDPG", "the 30k study"),
        ("300k zoo", "AEDDPG", "the zoo's settings"),
        ("300k zoo", "DDPG", "SB3 DDPG, beside it"),
    ),
    "aetd3": (),
}
PAGES = {name: f"docs/modules/{name}.md" for name in PAGE_ROWS}


def page_table(name: str) -> str:
    """:return: The table of an algorithm's page: one row per published folder of its runs, with the code's state,
    the results' commits and the command that reruns them"""
    rows = PAGE_ROWS[name]
    if not rows:
        return "No run of this class alone is published yet."
    lines = [
        "| env, budget | variant | runs | deployed | agent | folder, code (results' commits) | settings |",
        "| --- | --- | ---: | ---: | ---: | --- | --- |",
    ]
    for key, algorithm, variant in rows:
        published = PUBLISHED[key]
        runs = published.runs(algorithm)
        if not runs:
            raise ValueError(f"docs/{published.folder}/{algorithm} holds no finished run")
        members = runs[0]["distributions"]
        deployed_member = "deployed" if "deployed" in members else ("champion" if "champion" in members else "agent")
        aggregate = over_seeds if published.budget == "30k" else lambda values: f"{np.mean(values):.1f}"
        deployed = aggregate(member_means(published, algorithm, deployed_member))
        agent = aggregate(member_means(published, algorithm, "agent")) if "agent" in members else ""
        lines.append(
            f"| {published.env}, {published.budget} | {variant} | {len(runs)} | {deployed} | {agent} "
            f"| `docs/{published.folder}/{algorithm}`, {published.stage} ({published.commits}) "
            f"| {published.described(algorithm)} |"
        )
    return "\n".join(lines)


def tables() -> dict[tuple[str, str], str]:
    """:return: Every table, by (page, marker name)"""
    made = {("README.md", "results"): readme_table()}
    for name, path in PAGES.items():
        made[path, "results"] = page_table(name)
    return made


def marked(text: str, name: str) -> re.Match | None:
    """:return: The span between ``<!-- tables.py:name -->`` and the next ``<!-- tables.py:end -->`` in ``text``"""
    return re.search(rf"<!-- tables\.py:{re.escape(name)} -->\n(.*?)\n<!-- tables\.py:end -->", text, re.DOTALL)


def differences() -> list[str]:
    """:return: Each page and marker whose table is not what :func:`tables` makes (or that has no such marker)"""
    wrong = []
    for (page, name), table in tables().items():
        with open(os.path.join(ROOT, page)) as file:
            match = marked(file.read(), name)
        if match is None or match.group(1) != table:
            wrong.append(f"{page} ({name})")
    return wrong


def write() -> None:
    """Write every table into its page, between its markers (which must be there)"""
    for (page, name), table in tables().items():
        path = os.path.join(ROOT, page)
        with open(path) as file:
            text = file.read()
        match = marked(text, name)
        if match is None:
            raise ValueError(f"{page} has no <!-- tables.py:{name} --> ... <!-- tables.py:end --> markers")
        with open(path, "w") as file:
            file.write(text[: match.start(1)] + table + text[match.end(1) :])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    parser.add_argument("--write", action="store_true", help="write the tables into the pages")
    parser.add_argument("--check", action="store_true", help="exit 1 if a page does not hold its table")
    args = parser.parse_args()
    if args.write:
        write()
    elif args.check:
        wrong = differences()
        for page in wrong:
            print(f"{page}: not what benchmarks/tables.py makes (python benchmarks/tables.py --write)")
        return 1 if wrong else 0
    else:
        for (page, name), table in tables().items():
            print(f"{page} ({name}):\n{table}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
