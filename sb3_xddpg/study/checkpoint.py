"""Checkpoints of a study run (``<run dir>/checkpoint/``), so that a run continues where it stopped."""

import os
import pickle
import random
import shutil
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_xddpg.study.episodes import EpisodeRecord, continue_episodes

MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.pkl"
STATE_FILE = "state.pkl"


@dataclass
class CheckpointState:
    """
    What a run needs besides its model to continue as if it had not stopped.

    :param num_timesteps: The model's ``num_timesteps`` when the checkpoint was written (checked at load)
    :param training_s: Training wall-clock seconds so far (measurement excluded, see ``StudyClock``)
    :param training_cpu_s: Process CPU seconds of training so far (measurement excluded)
    :param csv_sizes: Byte size of each results CSV (by file name) when the checkpoint was written
    :param callbacks: ``state_dict()`` of each measuring callback, by class name
    :param rng: The global random generators (Python, NumPy, torch)
    :param episodes: The training envs' open episodes (:func:`~.record_episodes`; None: the resumed run begins new ones)
    """

    num_timesteps: int
    training_s: float
    training_cpu_s: float
    csv_sizes: dict[str, int] = field(default_factory=dict)
    callbacks: dict[str, dict[str, Any]] = field(default_factory=dict)
    rng: dict[str, Any] = field(default_factory=dict)
    episodes: list[EpisodeRecord] | None = None


def global_rng_state() -> dict[str, Any]:
    """:return: The state of Python's, NumPy's and torch's global random generators"""
    return dict(python=random.getstate(), numpy=np.random.get_state(), torch=th.get_rng_state())


def set_global_rng_state(state: dict[str, Any]) -> None:
    """:param state: What :func:`global_rng_state` returned"""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    th.set_rng_state(state["torch"])


class RunCheckpoint:
    """
    The checkpoint folder of one run.

    :param run_dir: The run's results folder; the checkpoint lives in its ``checkpoint/`` subfolder
    """

    def __init__(self, run_dir: str) -> None:
        self.run_dir = run_dir
        self.path = os.path.join(run_dir, "checkpoint")
        self._new = self.path + ".new"
        self._old = self.path + ".old"

    def _current(self) -> str | None:
        """:return: The folder of the newest complete checkpoint, None if there is none"""
        for path in (self.path, self._old):  # .old is the complete one if a kill fell between the two renames
            if os.path.exists(os.path.join(path, STATE_FILE)):
                return path
        return None

    def exists(self) -> bool:
        return self._current() is not None

    def save(self, model: BaseAlgorithm, state: CheckpointState) -> None:
        """
        Write a complete checkpoint, then put it in the place of the previous one.

        :param model: The model being trained
        :param state: Everything else the run needs to continue
        """
        shutil.rmtree(self._new, ignore_errors=True)
        os.makedirs(self._new)
        model.save(os.path.join(self._new, MODEL_FILE))
        if isinstance(model, OffPolicyAlgorithm):
            model.save_replay_buffer(os.path.join(self._new, BUFFER_FILE))
        with open(os.path.join(self._new, STATE_FILE), "wb") as file:
            pickle.dump(state, file)
        shutil.rmtree(self._old, ignore_errors=True)
        if os.path.exists(self.path):
            os.rename(self.path, self._old)
        os.rename(self._new, self.path)
        shutil.rmtree(self._old, ignore_errors=True)

    def load_state(self) -> CheckpointState:
        """
        :return: The newest checkpoint's state
        :raises ValueError: if there is no checkpoint
        """
        path = self._current()
        if path is None:
            raise ValueError(f"{self.run_dir} has no checkpoint to resume from")
        with open(os.path.join(path, STATE_FILE), "rb") as file:
            state: CheckpointState = pickle.load(file)
        return state

    def load(self, model_class: type[BaseAlgorithm], env: Any) -> tuple[BaseAlgorithm, CheckpointState]:
        """
        :param model_class: The run's algorithm class
        :param env: A new training env for the loaded model
        :return: The model with its replay buffer, and the saved state (global generators and open episodes restored)
        :raises ValueError: if there is no checkpoint, a file of it is missing, or its model does not match its state
        """
        path = self._current()
        state = self.load_state()
        assert path is not None
        needed = [MODEL_FILE] + ([BUFFER_FILE] if issubclass(model_class, OffPolicyAlgorithm) else [])
        missing = [name for name in needed if not os.path.exists(os.path.join(path, name))]
        if missing:
            raise ValueError(
                f"{path} is incomplete: {', '.join(missing)} missing beside {STATE_FILE}; "
                "delete the checkpoint folder to restart the run"
            )
        episodes = state.episodes  # None in a checkpoint written before episodes were kept
        model = model_class.load(os.path.join(path, MODEL_FILE), env=env, device="cpu", force_reset=episodes is None)
        if isinstance(model, OffPolicyAlgorithm):
            model.load_replay_buffer(os.path.join(path, BUFFER_FILE))
        if model.num_timesteps != state.num_timesteps:
            raise ValueError(
                f"{path}: the model is at {model.num_timesteps} steps but the checkpoint's state at "
                f"{state.num_timesteps}: the checkpoint is inconsistent, delete it to restart the run"
            )
        if episodes is not None:
            continue_episodes(model, episodes)
        set_global_rng_state(state.rng)
        return model, state

    def truncate_csvs(self, state: CheckpointState) -> None:
        """Cut every results CSV back to its size at the checkpoint (rows after it are played again)."""
        for name, size in state.csv_sizes.items():
            path = os.path.join(self.run_dir, name)
            if os.path.exists(path) and os.path.getsize(path) > size:
                with open(path, "r+b") as file:
                    file.truncate(size)

    def remove(self) -> None:
        for path in (self.path, self._new, self._old):
            shutil.rmtree(path, ignore_errors=True)


class CheckpointCallback(BaseCallback):
    """
    Writes a :class:`RunCheckpoint` every ``save_freq`` environment steps (``num_timesteps``, every step counted).

    :param checkpoint: Where to write
    :param save_freq: Environment steps between two checkpoints (>= 1)
    :param make_state: Returns the run's :class:`CheckpointState` at the moment of saving
    """

    def __init__(self, checkpoint: RunCheckpoint, save_freq: int, make_state: Any) -> None:
        super().__init__()
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1, got {save_freq}")
        self.checkpoint = checkpoint
        self.save_freq = save_freq
        self.make_state = make_state
        self.next_save = 0

    def _on_training_start(self) -> None:
        self.next_save = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq

    def _maybe_save(self) -> None:
        if self.model.num_timesteps >= self.next_save:
            self.checkpoint.save(self.model, self.make_state())
            self.next_save = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if not isinstance(self.model, OffPolicyAlgorithm):
            self._maybe_save()
        return True

    def _on_rollout_start(self) -> None:
        # Off-policy: when the steps taken are in the replay buffer and trained on (and a generation due has run).
        if isinstance(self.model, OffPolicyAlgorithm):
            self._maybe_save()
