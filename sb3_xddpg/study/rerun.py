"""Rerunning a study run from its own ``config.json`` with today's code, the defaults changed since pinned back."""

import dataclasses
import glob
import json
import os
from dataclasses import dataclass
from typing import Any

from sb3_xddpg.study.config import StudyConfig
from sb3_xddpg.version import __version__

STAGES = (
    "0.1.0",
    "0.2.0",
    "0.3.0",
    "0.4.0",
    "0.5.0",
    "0.6.0.dev0",
    "0.6.0.dev0+e85ca39",
    "0.6.0.dev0+ffde789",
)
"""The code's states between two changes of a default, oldest first: a version, or within 0.6.0.dev0 the commit that
began the state (the bridges on by default at e85ca39, the adaptive bridges at ffde789). The last is today's."""

CURRENT_STAGE = STAGES[-1]
"""The stage a run made now records (``as_of`` in its ``config.json``)."""


@dataclass(frozen=True)
class DefaultChange:
    """
    A default that changed: from ``stage`` on, ``setting`` of ``algorithms`` is ``after``; before, ``before``.

    :param stage: The first stage (:data:`STAGES`) with the new default
    :param commit: The commit that changed it
    :param algorithms: The study's algorithms whose constructor had the old default (``"study"``: a study setting)
    :param setting: The constructor's (or the study's) setting
    :param before: Its value before ``stage``
    :param after: Its default since (checked against the constructors' by the tests)
    """

    stage: str
    commit: str
    algorithms: tuple[str, ...]
    setting: str
    before: Any
    after: Any


DEFAULT_CHANGES = (
    DefaultChange("0.2.0", "e798cc3", ("AEDDPG", "XDDPG"), "gradient_steps", 1, -1),
    # The champion chosen on held-out episodes; before, the best scalar fitness ever (champion_eval_episodes=0).
    DefaultChange("0.2.0", "e798cc3", ("study",), "champion_eval_episodes", 0, 3),
    DefaultChange("0.4.0", "c7d88c4", ("GA", "XDDPG"), "common_random_numbers", False, True),
    DefaultChange("0.5.0", "fa83e83", ("XDDPG",), "common_random_numbers", True, False),
    DefaultChange("0.6.0.dev0", "3d7c4ec", ("GA", "XDDPG"), "mutation_sigma", 0.02, 0.3),
    DefaultChange("0.6.0.dev0", "3d7c4ec", ("GA", "XDDPG"), "champion_budget", 1.0, 0.1),
    DefaultChange("0.6.0.dev0", "3d7c4ec", ("GA", "XDDPG"), "n_eval_episodes", 5, 1),
    DefaultChange("0.6.0.dev0+e85ca39", "e85ca39", ("XDDPG", "XTD3"), "guided_fraction", 0.0, 0.5),
    DefaultChange("0.6.0.dev0+e85ca39", "e85ca39", ("XDDPG", "XTD3"), "elite_pull", 0.0, 0.1),
    DefaultChange("0.6.0.dev0+ffde789", "ffde789", ("XDDPG", "XTD3"), "guided_patience", 0, 3),
    DefaultChange("0.6.0.dev0+ffde789", "ffde789", ("XDDPG", "XTD3"), "pull_target", "champion", "duel"),
)
"""Every change of a default that a published run's ``config.json`` does not record, oldest first."""

RUN_KEYS = ("algorithm", "seed", "seeds", "as_of", "sb3_xddpg_version")
"""What a ``config.json`` holds beside the study's settings: the run, its study's seeds, its stage and version."""


def changes_after(stage: str) -> list[DefaultChange]:
    """
    :param stage: One of :data:`STAGES`
    :return: The changes a run of ``stage`` did not have yet
    :raises ValueError: for a stage that is not one of :data:`STAGES`
    """
    if stage not in STAGES:
        raise ValueError(f"Unknown stage {stage!r}; choose one of {list(STAGES)}")
    return [change for change in DEFAULT_CHANGES if STAGES.index(change.stage) > STAGES.index(stage)]


def config_files(path: str) -> list[str]:
    """
    :param path: A ``config.json``, a run's folder or any folder above runs' folders
    :return: The ``config.json`` files it names or holds, sorted
    :raises FileNotFoundError: when it names none
    """
    if os.path.isfile(path):
        return [path]
    found = sorted(glob.glob(os.path.join(path, "**", "config.json"), recursive=True))
    if not found:
        raise FileNotFoundError(f"{path} is no config.json and holds none")
    return found


def rerun_config(path: str, out: str, as_of: str | None = None, seeds: list[int] | None = None) -> StudyConfig:
    """
    :param path: A run's ``config.json``
    :param out: The results folder of the rerun (the run's layout under it)
    :param as_of: The run's stage (:data:`STAGES`); None: the one the file records
    :param seeds: Seeds of the rerun (None: the run's own)
    :return: The study settings that run it again: the file's, every default changed since its stage pinned to then
    :raises ValueError: when the file records no stage and none is given, or holds a setting the study does not know
    """
    with open(path) as file:
        saved = json.load(file)
    stage = as_of if as_of is not None else saved.get("as_of")
    if stage is None:
        raise ValueError(
            f"{path} records no stage (it predates 'as_of'): give the code's state the run was made with, --as-of one "
            f"of {list(STAGES)} (the docs' command for a published table says which)"
        )
    algorithm = saved["algorithm"]
    settings = {name: value for name, value in saved.items() if name not in RUN_KEYS}
    known = {item.name for item in dataclasses.fields(StudyConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(f"{path} holds settings the study does not know: {unknown}")
    changes = changes_after(stage)
    for change in changes:
        if change.algorithms == ("study",):
            settings.setdefault(change.setting, change.before)
    settings.update(out=out, seeds=list(seeds) if seeds is not None else [saved["seed"]], algorithms=[algorithm])
    config = StudyConfig(**settings)
    pinned = dict(config.algorithm_kwargs.get(algorithm, {}))
    for change in changes:
        if algorithm not in change.algorithms or change.setting in pinned:
            continue
        if change.setting in known and getattr(config, change.setting) is not None:
            continue  # the study passes this setting itself
        pinned[change.setting] = change.before
    config.algorithm_kwargs = {**config.algorithm_kwargs, algorithm: pinned} if pinned else config.algorithm_kwargs
    return config


def stamp() -> dict[str, str]:
    """:return: What a run made now records in its ``config.json`` beside its settings: its stage and version"""
    return dict(as_of=CURRENT_STAGE, sb3_xddpg_version=__version__)
