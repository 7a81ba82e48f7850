"""
Evaluation of a whole population, one job per module (docs/architecture.md's table): for the same population and
seeds every evaluator returns the same returns, lengths and transitions, in the same order.
"""

from sb3_xddpg.common.evaluation.envs import EnvFactory, population_env_factory
from sb3_xddpg.common.evaluation.failures import EvaluationWorkerError
from sb3_xddpg.common.evaluation.in_process import InProcessEvaluator
from sb3_xddpg.common.evaluation.kinds import EVALUATOR_KINDS, check_evaluator_args, make_evaluator, resolve_evaluator
from sb3_xddpg.common.evaluation.rollout import rollout_population
from sb3_xddpg.common.evaluation.types import (
    EvaluationRequest,
    IndividualEvaluationError,
    ObservationNormalizer,
    PendingEvaluation,
    PopulationEvaluator,
    PopulationRollout,
    Transitions,
)
from sb3_xddpg.common.evaluation.workers import ProcessEvaluator, RayEvaluator

__all__ = [
    "EVALUATOR_KINDS",
    "EnvFactory",
    "EvaluationRequest",
    "EvaluationWorkerError",
    "InProcessEvaluator",
    "IndividualEvaluationError",
    "ObservationNormalizer",
    "PendingEvaluation",
    "PopulationEvaluator",
    "PopulationRollout",
    "ProcessEvaluator",
    "RayEvaluator",
    "Transitions",
    "check_evaluator_args",
    "make_evaluator",
    "population_env_factory",
    "resolve_evaluator",
    "rollout_population",
]
