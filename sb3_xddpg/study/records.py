"""What the study's measuring callbacks record with: a training clock without their time, and a CSV writer."""

import csv
import os
import time
from typing import Any

import numpy as np

from sb3_xddpg.common.notices import warn


class StudyClock:
    """
    Training wall-clock and CPU time since ``start()``, less the time spent inside ``with clock:`` blocks.
    """

    def __init__(self) -> None:
        self.start()
        self._since: tuple[float, float] | None = None

    def start(self, training_s: float = 0.0, training_cpu_s: float = 0.0) -> None:
        """
        :param training_s: Training wall-clock seconds already done (a resumed run)
        :param training_cpu_s: Training CPU seconds already done (a resumed run)
        """
        self.start_time = time.perf_counter() - training_s
        self.start_cpu = time.process_time() - training_cpu_s
        self.measured = 0.0
        self.measured_cpu = 0.0

    def __enter__(self) -> "StudyClock":
        self._since = (time.perf_counter(), time.process_time())
        return self

    def __exit__(self, *args: Any) -> None:
        assert self._since is not None
        self.measured += time.perf_counter() - self._since[0]
        self.measured_cpu += time.process_time() - self._since[1]
        self._since = None

    def training_seconds(self) -> float:
        """:return: Seconds since ``start()``, minus the measurement time"""
        return time.perf_counter() - self.start_time - self.measured

    def training_cpu_seconds(self) -> float:
        """:return: Process CPU seconds since ``start()``, minus those of measurement"""
        return time.process_time() - self.start_cpu - self.measured_cpu


class CsvWriter:
    """
    Appends rows to a CSV file and flushes each one; a file that holds rows already keeps its header.

    :param path: File to write (its folder is created); None writes nothing
    :param columns: Column names, written as a header when the file is new
    :raises ValueError: if the file's header has a column that is not in ``columns``
    """

    def __init__(self, path: str | None, columns: list[str]) -> None:
        self.path = path
        self.columns = columns
        if path is None:
            return
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        header: list[str] = []
        has_rows = False
        if os.path.exists(path):
            with open(path, newline="") as file:
                reader = csv.reader(file)
                header = next(reader, [])
                has_rows = next(reader, None) is not None
        if not has_rows:  # new, empty, or a header and no row yet (a checkpoint taken before the first)
            with open(path, "w", newline="") as file:
                csv.writer(file).writerow(columns)
            return
        unknown = [c for c in header if c not in columns]
        if unknown:
            raise ValueError(f"{path} has columns this version does not write: {unknown} (it writes {columns})")
        missing = [c for c in columns if c not in header]
        if missing:
            warn(f"{path} was begun without the columns {missing}: its new rows do not have them either")
        self.columns = header

    def write(self, row: dict[str, Any]) -> None:
        if self.path is None:
            return
        with open(self.path, "a", newline="") as file:
            csv.writer(file).writerow([_format(row.get(c, "")) for c in self.columns])


def _format(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return " ".join(f"{v:.6g}" for v in value)
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    return value
