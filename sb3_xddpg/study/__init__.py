"""
The Generalization Limit study (see ``docs/results.md``).

- :func:`estimate_fitness_distribution` / :func:`estimate_population_distributions`: the returns of many
  noise-free episodes of an individual (a population row, the champion, any SB3 policy), with mean, std and
  quantiles (:class:`FitnessDistribution`);
- :class:`FitnessDistributionCallback`: tracks a GA / X-DDPG run like the paper (best-in-history individuals,
  last population), logs the overestimation gap and writes every record to CSV;
- :class:`LearningCurveCallback`: periodic noise-free evaluation of any SB3 algorithm (env steps and
  wall-clock), measurement kept out of the budget;
- :func:`run_study` / ``python -m sb3_xddpg.study``: GA, X-DDPG, AE-DDPG, DDPG and ARS at one env-step budget
  (X-TD3, AE-TD3 and TD3 too when asked for);
  :func:`write_report` (in ``sb3_xddpg.study.plots``, needs matplotlib and pandas): the four figures and the table.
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
