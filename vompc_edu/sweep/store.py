"""The results table of a study's output directory, written incrementally and read back."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vompc_edu import checks

__all__ = ["FORMATS", "ResultStore", "normalise", "read_results"]

FORMATS = ("parquet", "csv")
"""The table formats a store writes."""


def _parquet_available() -> bool:
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


_INT_COLUMNS = (
    "run",
    "seed_index",
    "seed",
    "obstacles",
    "collisions",
    "obstacle_collisions",
    "robot_collisions",
    "collision_samples",
    "encounter_samples",
    "steps_with_slack",
    "fallbacks",
    "fallback_backend",
    "fallback_shifted_plan",
    "fallback_brake",
    "robot_steps",
    "robot_steps_solved",
)
_FLOAT_COLUMNS = (
    "obstacle_speed_fraction",
    "obstacle_speed_fraction_min",
    "obstacle_speed",
    "obstacle_radius_max",
    "simulated_time",
    "min_obstacle_clearance",
    "min_robot_distance",
    "min_robot_clearance",
    "mean_tracking_error",
    "mean_tracking_error_max",
    "final_tracking_error",
    "final_tracking_error_max",
    "final_formation_error",
    "final_formation_error_max",
    "mean_shape_error",
    "max_shape_error",
    "encounter_mean_shape_error",
    "encounter_max_shape_error",
    "max_abs_input",
    "input_bound",
    "slack_total",
    "slack_max",
    "solve_time_median",
    "solve_time_p90",
    "solve_time_max",
    "build_time_median",
    "run_time",
)
_STR_COLUMNS = (
    "hash",
    "study",
    "scenario",
    "controller",
    "status",
    "error",
    "encounter",
    "status_counts",
    "solver_used",
    "host",
    "version",
)


def normalise(df):
    """Column types that survive Parquet, CSV and concatenation of partial tables."""
    import pandas as pd

    for col in _INT_COLUMNS:
        if col in df:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype("Int64")
    for col in _FLOAT_COLUMNS:
        if col in df:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype("float64")
    for col in _STR_COLUMNS:
        if col in df:
            df[col] = df[col].astype("string").fillna("")
    if "collided" in df:
        df["collided"] = df["collided"].astype("boolean")
    return df


class ResultStore:
    """The results table of one output directory, written incrementally.

    Finished rows go to `parts/part-*.{parquet,csv}` (each written to a temporary name and
    renamed, so a killed sweep leaves whole files only); `consolidate` merges the parts into
    `results.{parquet,csv}`. Per content hash the last succeeded row wins, or the last
    failed one when none succeeded.
    """

    def __init__(self, directory: str | os.PathLike[str], fmt: str = "parquet") -> None:
        checks.choice(fmt, "fmt", FORMATS)
        if fmt == "parquet" and not _parquet_available():
            print("vompc: pyarrow is not installed; writing CSV instead", file=sys.stderr)
            fmt = "csv"
        self.directory = Path(directory)
        other = "csv" if fmt == "parquet" else "parquet"
        if (self.directory / f"results.{other}").exists() and not (
            self.directory / f"results.{fmt}"
        ).exists():
            raise ValueError(
                f"{self.directory} holds results.{other}; use format {other!r} to continue it"
            )
        self.format = fmt
        self.parts = self.directory / "parts"
        self._counter = 0

    @classmethod
    def existing(cls, directory: str | os.PathLike[str]) -> ResultStore | None:
        """The store of a directory that already holds results (either format), or ``None``."""
        d = Path(directory)
        for fmt in FORMATS:
            parts = d / "parts"
            if (d / f"results.{fmt}").exists() or (
                parts.is_dir() and any(p.suffix == f".{fmt}" for p in parts.iterdir())
            ):
                return cls(d, fmt)
        return None

    @property
    def path(self) -> Path:
        """The consolidated table."""
        return self.directory / f"results.{self.format}"

    def _write(self, df, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        if self.format == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
        os.replace(tmp, path)

    def _read(self, path: Path):
        import pandas as pd

        if path.suffix == ".parquet":
            return pd.read_parquet(path)
        return pd.read_csv(path, keep_default_na=True)

    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write finished rows as a new part file."""
        import pandas as pd

        if not rows:
            return
        self.parts.mkdir(parents=True, exist_ok=True)
        self._counter += 1
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._counter:06d}.{self.format}"
        self._write(normalise(pd.DataFrame(list(rows))), self.parts / name)

    def part_files(self) -> list[Path]:
        """Part files in the order they were written."""
        if not self.parts.is_dir():
            return []
        return sorted(p for p in self.parts.iterdir() if p.suffix == f".{self.format}")

    def read(self):
        """The results table with every finished part, one row per content hash."""
        import pandas as pd

        frames = []
        if self.path.exists():
            frames.append(self._read(self.path))
        frames += [self._read(p) for p in self.part_files()]
        frames = [normalise(f) for f in frames if len(f)]
        if not frames:
            return pd.DataFrame(
                {"hash": pd.Series(dtype="string"), "status": pd.Series(dtype="string")}
            )
        df = pd.concat(frames, ignore_index=True)
        order = (df["status"] == "ok").astype(int)
        df = df.iloc[np.argsort(order.to_numpy(), kind="stable")]
        df = df.drop_duplicates("hash", keep="last")
        return normalise(df.sort_values("run", kind="stable").reset_index(drop=True))

    def consolidate(self):
        """Merge the parts into the results table, remove them and return the table."""
        parts = self.part_files()
        df = self.read()
        if parts or not self.path.exists():
            if len(df) or parts:
                self.directory.mkdir(parents=True, exist_ok=True)
                self._write(df, self.path)
            for p in parts:
                p.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            self.parts.rmdir()  # only when empty
        return df


def read_results(directory: str | os.PathLike[str]):
    """The results table of a sweep's output directory (parts of an interrupted run included).

    Raises
    ------
    FileNotFoundError
        When the directory holds no results.
    """
    store = ResultStore.existing(directory)
    if store is None:
        raise FileNotFoundError(f"{Path(directory)}: no results.parquet or results.csv")
    return store.read()
