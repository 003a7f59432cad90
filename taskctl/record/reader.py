"""RecordingData: a taskctl recording (.rrd) read back, for scripts, figures and tests."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray
from rerun.chunk import RrdReader

from taskctl.errors import ConfigError
from taskctl.record.entities import SIM_TIME

FloatArray = NDArray[np.float64]


class RecordingData:
    """A recording read back with Rerun's reader (rerun.chunk.RrdReader), indexed by entity.

    For scripts and tests that need the logged numbers (e.g. the docs figure); a file without
    a footer (the process was killed) is read by scanning, up to its last complete chunk.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._temporal: dict[str, list[Any]] = {}
        self._static: dict[str, list[Any]] = {}
        with warnings.catch_warnings():  # "no footer": expected after a crash, still readable
            warnings.simplefilter("ignore", category=rr.error_utils.RerunWarning)
            try:
                reader = RrdReader(self.path)
                for chunk in reader.stream():
                    target = self._static if chunk.is_static else self._temporal
                    target.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
            except Exception as exc:  # Rerun raises bare exceptions for a file it cannot read
                raise ConfigError(f"{self.path}: not a readable recording: {exc}") from exc

    @property
    def entities(self) -> set[str]:
        """Every entity path in the recording (with a leading '/')."""
        return set(self._temporal) | set(self._static)

    def column(self, entity: str, component: str) -> tuple[FloatArray, list[Any]]:
        """(sim_time [s], values) of a temporal component, in time order."""
        times: list[FloatArray] = []
        values: list[Any] = []
        for batch in self._temporal.get(_abs(entity), []):
            if component in batch.schema.names and SIM_TIME in batch.schema.names:
                times.append(batch.column(SIM_TIME).cast("int64").to_numpy() / 1e9)
                values.extend(batch.column(component).to_pylist())
        if not times:
            return np.empty(0), []
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        return t[order], [values[i] for i in order]

    def scalars(self, entity: str) -> tuple[FloatArray, FloatArray]:
        """(sim_time [s], values (rows, k)) of a Scalars entity; NaN where a value is null.

        An entity with no rows (or none of that name) gives empty arrays, values (0, 0).
        """
        t, rows = self.column(entity, "Scalars:scalars")
        if not rows:
            return t, np.empty((0, 0))
        clean = [[math.nan if v is None else v for v in row or ()] for row in rows]
        return t, np.array(clean, dtype=float).reshape(len(t), -1)

    def static(self, entity: str, component: str) -> list[Any]:
        """Values of a static component (last logged first row), [] if absent."""
        for batch in reversed(self._static.get(_abs(entity), [])):
            if component in batch.schema.names:
                return list(batch.column(component).to_pylist()[-1] or [])
        return []


def _abs(entity: str) -> str:
    return entity if entity.startswith("/") else "/" + entity
