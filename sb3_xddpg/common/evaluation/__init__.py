"""
Evaluation of a whole population, one job per module (each imports only the ones above it):

- :mod:`~sb3_xddpg.common.evaluation.types`: what an evaluation takes and gives (:class:`ObservationNormalizer`,
  :class:`Transitions`, :class:`PopulationRollout`), the evaluator interface (:class:`PopulationEvaluator`) and the
  handle of a submitted evaluation (:class:`PendingEvaluation`);
- :mod:`~sb3_xddpg.common.evaluation.envs`: the environments the population plays (copies of the training env,
  seen through its observation wrappers);
- :mod:`~sb3_xddpg.common.evaluation.rollout`: the lockstep rollout with one batched forward pass per step;
- :mod:`~sb3_xddpg.common.evaluation.in_process`: :class:`InProcessEvaluator`;
- :mod:`~sb3_xddpg.common.evaluation.failures`: a worker's failure: the error it sends back when its own cannot
  travel by name, and :class:`EvaluationWorkerError`, which names the worker, the individual(s) and the seed;
- :mod:`~sb3_xddpg.common.evaluation.blocks`: what the worker evaluators share: the population split into
  blocks, the worker that evaluates one, and the blocks' results merged into the in-process one;
- :mod:`~sb3_xddpg.common.evaluation.workers`: :class:`ProcessEvaluator` and :class:`RayEvaluator`;
- :mod:`~sb3_xddpg.common.evaluation.kinds`: the evaluator kinds, the ``"auto"`` rule and :func:`make_evaluator`.

For the same population and seeds every evaluator returns the same returns, lengths and transitions (in the
same order).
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
