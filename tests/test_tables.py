"""The published results tables hold what benchmarks/tables.py makes from the runs' files, and every published run
reruns from its config.json. Only committed JSON files are read: no training."""

import glob
import json
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import tables  # noqa: E402  (benchmarks/ is a folder of scripts, not a package)

from sb3_xddpg.study.rerun import RUN_KEYS, STAGES, rerun_config  # noqa: E402


def test_the_pages_hold_the_tables_the_script_makes():
    assert tables.differences() == [], "run: python benchmarks/tables.py --write"


def test_a_changed_run_changes_a_table(monkeypatch):
    # The check can fail: a run read with another mean gives another README table.
    original = tables.member_means
    monkeypatch.setattr(tables, "member_means", lambda *args: [value + 1 for value in original(*args)])
    assert ("README.md (results)") in tables.differences()


def _folder_of(config: str) -> str:
    """:return: The published folder (under docs/) of a run's config.json: the part above <algorithm>/seed_<n>"""
    return os.path.relpath(os.path.dirname(os.path.dirname(os.path.dirname(config))), ROOT / "docs")


CONFIGS = sorted(glob.glob(str(ROOT / "docs" / "study_*" / "**" / "config.json"), recursive=True))


def test_every_published_folder_has_a_stage():
    stages = tables.published_stages()
    assert CONFIGS and {_folder_of(config) for config in CONFIGS} == set(stages)
    assert set(stages.values()) <= set(STAGES)


def test_every_published_run_reruns_with_its_own_settings():
    for config in CONFIGS:
        _check_rerun(config)


def _check_rerun(config: str) -> None:
    """Rerun settings of one published run: the file's, and the pins only where it says nothing."""
    saved = json.load(open(config))
    again = rerun_config(config, out="rerun", as_of=saved.get("as_of") or tables.published_stages()[_folder_of(config)])
    algorithm = saved["algorithm"]
    assert again.algorithms == [algorithm] and again.seeds == [saved["seed"]] and again.out == "rerun"
    for name, value in saved.items():
        if name not in (*RUN_KEYS, "algorithms", "out", "algorithm_kwargs", "verbose"):
            assert getattr(again, name) == value, (config, name)
    # What the file sets is kept; the pins only add what it does not say.
    kwargs = again.algorithm_kwargs.get(algorithm, {})
    assert saved.get("algorithm_kwargs", {}).get(algorithm, {}).items() <= kwargs.items(), config


def test_the_docs_rerun_commands_name_published_folders_and_their_stages():
    stages = tables.published_stages()
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    commands = []
    for page in pages:
        for folder, stage in re.findall(r"study rerun docs/(\S+?)(?:/[A-Z0-9]+)? --as-of (\S+)", page.read_text()):
            commands.append(folder)
            assert folder in stages, f"{page.name}: no published folder docs/{folder}"
            assert stage == stages[folder], f"{page.name}: docs/{folder} was made at {stages[folder]}, not {stage}"
    assert commands, "no rerun command in the docs"
