"""
Population evaluation outside the learner's process: local worker processes (:class:`ProcessEvaluator`) or Ray
actors (:class:`RayEvaluator`), each playing a block of the population's episodes with the in-process rollout, so
that the results, transitions included, are the in-process ones; a failed worker raises :class:`EvaluationWorkerError`.
"""

import importlib.util
import multiprocessing as mp
import os
import time
import traceback
from multiprocessing.connection import Connection, wait
from typing import Any

import cloudpickle
import numpy as np
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.evaluation.blocks import BlockParallelEvaluator, BlockWorker, split_population
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evaluation.failures import BlockFailure, EvaluationWorkerError, RemoteError, sendable_error
from sb3_xddpg.common.evaluation.types import PopulationRollout
from sb3_xddpg.common.notices import warn

# The evaluators of this module, and the names other code imports from here.
__all__ = [
    "BlockParallelEvaluator",
    "BlockWorker",
    "EvaluationWorkerError",
    "ProcessEvaluator",
    "RayEvaluator",
    "RemoteError",
    "ray_is_installed",
    "split_population",
    "usable_cores",
]


def usable_cores() -> int:
    """:return: CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _process_worker(remote: Connection, parent_remote: Connection, payload: bytes) -> None:
    """Main loop of a worker process: build a BlockWorker, then answer ("evaluate", task) until ("close", None)."""
    parent_remote.close()
    worker = None
    try:
        worker = BlockWorker(*cloudpickle.loads(payload))
        remote.send(("ready", worker.where()))
        while True:
            command, data = remote.recv()
            if command == "close":
                break
            try:
                remote.send(("ok", worker.evaluate(*data)))
            except Exception as error:
                remote.send(("error", (sendable_error(error), traceback.format_exc())))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass  # the parent went away: nobody to answer
    except Exception as error:
        remote.send(("error", (sendable_error(error), traceback.format_exc())))
    finally:
        if worker is not None:
            worker.close()
        remote.close()


class ProcessEvaluator(BlockParallelEvaluator):
    """
    Evaluates the population in ``n_workers`` local worker processes, which keep their envs until :meth:`close`.

    :param env_fn: Returns a new environment (cloudpickled to the workers)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of worker processes (None: one per usable core)
    :param max_envs: Upper bound on the environments alive at once in each worker
    :param start_method: multiprocessing start method (None: ``forkserver`` where available, else ``spawn``, as SB3's)
    :param timeout: Seconds an evaluation may take from its submission (None: no limit)
    """

    def __init__(
        self,
        env_fn: EnvFactory,
        actor: Actor,
        n_workers: int | None = None,
        max_envs: int = 128,
        start_method: str | None = None,
        timeout: float | None = None,
    ) -> None:
        super().__init__(env_fn, actor, usable_cores() if n_workers is None else n_workers, max_envs, timeout)
        if start_method is None:  # fork is unsafe once torch has started its threads
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        self.start_method = start_method
        self.processes: list[Any] = []
        self.remotes: list[Connection] = []
        # Workers that received a block of the running evaluation, and those that could not receive theirs.
        self.sent: list[int] = []
        self.early: dict[int, tuple[str, Any]] = {}

    def _name(self, worker: int) -> str:
        return f"worker {worker} (pid {self.processes[worker].pid})"

    def _start(self) -> None:
        context: Any = mp.get_context(self.start_method)  # typeshed's BaseContext lacks Process and Pipe
        payload = cloudpickle.dumps((self.env_fn, self.actor, self.max_envs))
        for _ in range(self.n_workers):
            remote, work_remote = context.Pipe()
            process = context.Process(target=_process_worker, args=(work_remote, remote, payload), daemon=True)
            process.start()
            work_remote.close()
            self.processes.append(process)
            self.remotes.append(remote)
        answers = self._collect(list(range(self.n_workers)))
        failed = {w: answer for w, answer in answers.items() if answer[0] != "ready"}
        if failed:
            details = "; ".join(
                f"{self._name(w)}: {data[0] if kind == 'error' else kind + ', ' + data}" for w, (kind, data) in failed.items()
            )
            self.close()
            raise EvaluationWorkerError(f"Evaluation workers failed to start: {details}", sorted(failed), [])

    def _collect(self, workers: list[int], deadline: float | None = None) -> dict[int, tuple[str, Any]]:
        """Wait for a message from each of ``workers``: ``("died", ...)`` if it exits, ``("timeout", ...)`` at ``deadline``."""
        answers: dict[int, tuple[str, Any]] = {}
        pending = set(workers)
        while pending:
            left = None if deadline is None else deadline - time.perf_counter()
            if left is not None and left <= 0:
                answers.update({w: ("timeout", self.timeout) for w in pending})
                break
            wait([self.remotes[w] for w in pending] + [self.processes[w].sentinel for w in pending], timeout=left)
            for w in list(pending):
                remote, process = self.remotes[w], self.processes[w]
                try:
                    if remote.poll():
                        answers[w] = remote.recv()
                    elif process.is_alive():
                        continue
                    else:
                        raise EOFError
                except (EOFError, OSError):
                    process.join(timeout=1.0)
                    answers[w] = ("died", f"exit code {process.exitcode}")
                pending.discard(w)
        return answers

    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        if not self.processes:
            self._start()
        self.sent, self.early = [], {}
        for w, (params, seeds) in enumerate(tasks):
            try:
                self.remotes[w].send(("evaluate", (params, seeds, *options)))
                self.sent.append(w)
            except (BrokenPipeError, OSError):
                self.processes[w].join(timeout=1.0)
                self.early[w] = ("died", f"exit code {self.processes[w].exitcode}")

    def _blocks_ready(self) -> bool:
        return all(self.remotes[w].poll() or not self.processes[w].is_alive() for w in self.sent)

    def _receive(self) -> list[PopulationRollout | BlockFailure]:
        answers = {**self._collect(self.sent, self._deadline), **self.early}
        outcomes: list[PopulationRollout | BlockFailure] = []
        for w in sorted(answers):
            kind, data = answers[w]
            if kind == "ok":
                outcomes.append(data)
            elif kind == "error":
                outcomes.append(BlockFailure(w, self._name(w), data[0], died=False, trace=data[1]))
            elif kind == "timeout":
                message = f"no answer {data:g} s after the submission (the evaluator's timeout)"
                outcomes.append(BlockFailure(w, self._name(w), message, died=True, timed_out=True))
            else:
                outcomes.append(BlockFailure(w, self._name(w), data, died=True))
        if any(isinstance(o, BlockFailure) and o.timed_out for o in outcomes):
            self._abandon()  # a hung worker would not read a "close"
        elif any(isinstance(o, BlockFailure) and o.died for o in outcomes):
            # The pool lost a worker: close it whole and start a new one on the next evaluation.
            self.close()
        return outcomes

    def _abandon(self) -> None:
        # Busy workers would only read a "close" once done: stop them now; the next evaluation starts a new pool.
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            process.join(timeout=5.0)
        for remote in self.remotes:
            remote.close()
        self.processes, self.remotes = [], []

    def close(self) -> None:
        for remote in self.remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=5.0)
            if process.is_alive():
                process.terminate()
                process.join(timeout=1.0)
        for remote in self.remotes:
            remote.close()
        self.processes, self.remotes = [], []
        self._drop_running()  # an evaluation still running is dropped with its workers


def ray_is_installed() -> bool:
    """:return: Whether Ray can be imported (``pip install sb3-xddpg[ray]``)."""
    return importlib.util.find_spec("ray") is not None


class RayEvaluator(BlockParallelEvaluator):
    """
    Evaluates the population as ``n_workers`` Ray actors (one CPU each) on the cluster ``ray.init`` reaches (an
    earlier one, else ``address``, ``RAY_ADDRESS`` or a new local one); every node needs sb3-xddpg and the env's
    packages. Actors keep their envs until :meth:`close` (at the end of ``learn``); a dead one is replaced.

    :param env_fn: Returns a new environment (cloudpickled by Ray)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of Ray actors (None: one per CPU of the cluster)
    :param max_envs: Upper bound on the environments alive at once in each actor
    :param address: Passed to ``ray.init`` when Ray is not initialized yet
    :param timeout: Seconds an evaluation may take from its submission (None: no limit)
    """

    def __init__(
        self,
        env_fn: EnvFactory,
        actor: Actor,
        n_workers: int | None = None,
        max_envs: int = 128,
        address: str | None = None,
        timeout: float | None = None,
    ) -> None:
        if not ray_is_installed():
            raise ImportError("evaluator='ray' needs Ray: pip install sb3-xddpg[ray]")
        import ray

        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        if n_workers is None:
            n_workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        super().__init__(env_fn, actor, n_workers, max_envs, timeout)
        self.remote_class = ray.remote(num_cpus=1)(BlockWorker)
        self.workers: list[Any] = [None] * n_workers
        self.names = [f"Ray worker {w}" for w in range(n_workers)]
        self.refs: list[Any] = []  # results of the running evaluation, one per block

    def _ensure_workers(self) -> None:
        import ray

        missing = [w for w, worker in enumerate(self.workers) if worker is None]
        if not missing:
            return
        free = ray.available_resources().get("CPU", 0.0)
        if free < len(missing):
            warn(
                f"Ray has {free:g} free CPUs of {ray.cluster_resources().get('CPU', 0.0):g} for {len(missing)} new "
                "workers of one CPU each: they wait until CPUs are free. Another model's Ray workers hold CPUs until "
                "its learn() returns or its close_population_evaluator() is called; n_eval_workers sets how many "
                "workers a model starts"
            )
        for w in missing:
            self.workers[w] = self.remote_class.remote(self.env_fn, self.actor, self.max_envs)
        places = ray.get([self.workers[w].where.remote() for w in missing])
        for w, (host, pid) in zip(missing, places, strict=True):
            self.names[w] = f"Ray worker {w} (pid {pid} on {host})"

    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        self._ensure_workers()
        self.refs = [self.workers[w].evaluate.remote(params, seeds, *options) for w, (params, seeds) in enumerate(tasks)]

    def _blocks_ready(self) -> bool:
        import ray

        done, _ = ray.wait(self.refs, num_returns=len(self.refs), timeout=0)
        return len(done) == len(self.refs)

    def _receive(self) -> list[PopulationRollout | BlockFailure]:
        import ray
        from ray.exceptions import GetTimeoutError, RayActorError, RayTaskError

        outcomes: list[PopulationRollout | BlockFailure] = []
        for w, ref in enumerate(self.refs):
            left = None if self._deadline is None else max(0.0, self._deadline - time.perf_counter())
            try:
                outcomes.append(ray.get(ref, timeout=left))
            except GetTimeoutError:
                message = f"no answer {self.timeout:g} s after the submission (the evaluator's timeout)"
                outcomes.append(BlockFailure(w, self.names[w], message, died=True, timed_out=True))
                ray.kill(self.workers[w])
                self.workers[w] = None  # replaced on the next evaluation
            except RayActorError as error:
                outcomes.append(BlockFailure(w, self.names[w], f"{type(error).__name__}: {error}", died=True))
                self.workers[w] = None  # replaced on the next evaluation
            except RayTaskError as error:
                cause = error.cause if isinstance(error.cause, BaseException) else str(error)
                outcomes.append(BlockFailure(w, self.names[w], cause, died=False, trace=str(error)))
        self.refs = []
        return outcomes

    def close(self) -> None:
        import ray

        if ray.is_initialized():
            for worker in self.workers:
                if worker is not None:
                    ray.kill(worker)
        self.workers = [None] * self.n_workers
        self.refs = []
        self._drop_running()  # an evaluation still running is dropped with its workers
