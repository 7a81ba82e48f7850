import re
import sys

import pytest
import torch as th

# Tolerances float32 holds on any CPU and BLAS kernel, for a number computed here against a recorded one or against
# another code path (a batched forward pass, a worker process): their sums of products round differently, by an ulp
# or a few (a recorded action of -0.08579385 came out as -0.08579373 on another CPU). OUTPUT: what a network gives
# (an action); RETURN: an episode return or fitness, a sum over many steps of such outputs.
OUTPUT_TOLERANCE = dict(rtol=1e-5, atol=1e-5)
RETURN_TOLERANCE = dict(rtol=1e-4, atol=1e-3)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    # The CI machine has 2 cores; one thread per test process keeps small-network tests fast and deterministic.
    th.set_num_threads(1)


def assert_warned_at_caller(record, pattern):
    """The warnings in ``record`` whose message matches ``pattern`` (at least one) name the calling test's file, the
    user's line, not the package's or SB3's."""
    caller = sys._getframe(1).f_code.co_filename
    found = [w for w in record if re.search(pattern, str(w.message))]
    assert found, [str(w.message) for w in record]
    assert all(w.filename == caller for w in found), [(w.filename, w.lineno) for w in found]


def capture_logs(model):
    """Give ``model`` a logger that keeps each row it writes. :return: The rows, dicts of key to value, as written"""
    from stable_baselines3.common.logger import KVWriter, Logger

    rows = []

    class Capture(KVWriter):
        def write(self, key_values, key_excluded, step=0):
            rows.append(dict(key_values))

        def close(self):
            pass

    model.set_logger(Logger(None, [Capture()]))
    return rows


def tiny_kwargs(model_class, **overrides):
    """Smallest settings that exercise every part of a model class (or a subclass of one) on Pendulum-v1 (200-step
    episodes)."""
    from sb3_xddpg import GA, XTD3
    from sb3_xddpg.common.evolution import EvolutionaryAlgorithm

    kwargs = dict(policy_kwargs=dict(net_arch=[16, 16]), seed=0)
    if not issubclass(model_class, GA):
        kwargs.update(learning_starts=50, buffer_size=5_000, batch_size=32, episodic_buffer_size=2_000)
    if issubclass(model_class, EvolutionaryAlgorithm):
        # One challenger and one held-out episode each: a generation costs 4 + 2 (+ 1 when the champion changes) episodes.
        # One elite of four, every generation challenging the champion, and the small mutations the tests were written
        # with, so that a few generations exercise all of it whatever the package defaults.
        kwargs.update(
            population_size=4,
            n_eval_episodes=1,
            n_champion_candidates=1,
            champion_eval_episodes=1,
            elite_fraction=0.25,
            champion_budget=1.0,
            mutation_sigma=0.02,
        )
    if issubclass(model_class, XTD3):  # XTD3 and XDDPG
        kwargs.update(generation_freq=200)
    kwargs.update(overrides)
    return kwargs
