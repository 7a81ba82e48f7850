"""
The Generalization Limit study (``docs/results.md``): fitness distributions (:func:`estimate_fitness_distribution`),
the study's callbacks (:class:`FitnessDistributionCallback`, :class:`LearningCurveCallback`), and :func:`run_study`
(``python -m sb3_xddpg.study``); the figures are ``sb3_xddpg.study.plots``' :func:`write_report`.
"""

from sb3_xddpg.study.callbacks import FitnessDistributionCallback, LearningCurveCallback, best_in_history
from sb3_xddpg.study.config import ALGORITHMS, PAPER_ALGORITHMS, StudyConfig
from sb3_xddpg.study.distribution import (
    FitnessDistribution,
    estimate_fitness_distribution,
    estimate_fitness_distributions,
    estimate_population_distributions,
)
from sb3_xddpg.study.records import StudyClock
from sb3_xddpg.study.runner import run_study

__all__ = [
    "ALGORITHMS",
    "PAPER_ALGORITHMS",
    "FitnessDistribution",
    "FitnessDistributionCallback",
    "LearningCurveCallback",
    "StudyClock",
    "StudyConfig",
    "best_in_history",
    "estimate_fitness_distribution",
    "estimate_fitness_distributions",
    "estimate_population_distributions",
    "run_study",
]
