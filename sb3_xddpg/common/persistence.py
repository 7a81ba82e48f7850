"""Saving a model so that a save that fails or is interrupted never destroys the file it was to replace."""

import os
import pathlib
import uuid
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_xddpg.common.notices import warn


class AtomicSaveMixin(BaseAlgorithm):
    """
    SB3's ``save``, written to a temporary file in the target's folder and renamed into place once complete, so that
    a save that raises or is killed leaves the previous file as it was; SB3's format and path rules.
    """

    def save(
        self,
        path: str | pathlib.Path | Any,
        exclude: Any = None,
        include: Any = None,
    ) -> None:
        """
        :param path: Where to save (a path, or a file object written to directly)
        :param exclude: Names of parameters to leave out, on top of the default ones (see SB3)
        :param include: Names of parameters that would be left out by default, to save anyway (see SB3)
        """
        if not isinstance(path, str | os.PathLike):
            super().save(path, exclude, include)
            return
        target = pathlib.Path(path)
        if target.suffix == "":
            target = pathlib.Path(f"{target}.zip")
        if target.is_dir():
            warn(f"Path '{target}' is a folder. Will save instead to {target}_2")
            target = pathlib.Path(f"{target}_2")
        target.parent.mkdir(parents=True, exist_ok=True)
        temporary = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
        try:
            with open(temporary, "xb") as file:
                super().save(file, exclude, include)  # SB3 writes to a file object as it is
                file.flush()
                os.fsync(file.fileno())
            os.replace(temporary, target)
        finally:
            temporary.unlink(missing_ok=True)
