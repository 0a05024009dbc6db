r"""Parameter sweeps and seeded Monte Carlo studies, run as tasks on Dask's distributed scheduler.

A *study* (a TOML file, format in `docs/sweeps.md`) names a base scenario and what varies:
a Cartesian grid over the controller kind, the scenario's duration, any `MPCSettings`
field or cost weight and the encounter parameters, times a number of seeds. Each seed
draws random obstacles (an *encounter*) with `numpy.random.default_rng`. One *run* is

    (base scenario with its variations and obstacles, controller kind, seed)
        -> Simulation(scenario, controller).run() -> compute_metrics(log)

flattened into one table row. A run is described by plain data (the scenario's TOML text,
the controller kind, the seed), so `run_task` can execute on any worker that has the
package installed; its content hash is the SHA-256 of the canonical JSON of that
description. Results are appended to `DIR/parts/` as runs finish and merged into
`DIR/results.parquet` (or `.csv`); a rerun skips every hash that already succeeded and
retries the failed ones.

Encounter geometry. Obstacle $j$ targets robot $i$ (drawn uniformly) at its arrival time
$t_a$: with the leader's direction of travel $\hat e_r = v_r(t_a) / \|v_r(t_a)\|$, the
obstacle moves along $\hat e = R(\theta)\, \hat e_r$ ($\theta$ the drawn heading, 180 deg
is head-on) at speed $s = f\, v_{max}$ ($f$ the drawn fraction of the model's top speed
`max_speed()`), and passes at time $t_a$ through the aim point
$$a = p_r(t_a) + d_i + \delta\, \hat n, \qquad \hat n = R(90^\circ)\, \hat e,$$
$\delta$ the drawn lateral offset [m]. So $p_{obs}(0) = a - s\, \hat e\, t_a$: were the
robot exactly on its slot, the two centres would be $|\delta|$ apart at $t_a$, a collision
whenever $|\delta|$ is below the sum of the body radii. Draws whose start leaves less than
`min_clearance` [m] between the obstacle and any robot's safety disc are redrawn.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import time
import tomllib
import uuid
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vompc_edu.scenario import (
    Scenario,
    ScenarioError,
    field_path,
    load_scenario,
    parse_toml_text,
    read_toml_file,
    scenario_from_dict,
)
from vompc_edu.settings import CostWeights, MPCSettings
from vompc_edu.sim import CONTROLLER_KINDS

__all__ = [
    "CONTROLLER_KINDS",
    "TIMING_COLUMNS",
    "EncounterSpec",
    "ResultStore",
    "SweepSpec",
    "SweepSpecError",
    "SweepSummary",
    "content_hash",
    "execute_tasks",
    "list_studies",
    "load_spec",
    "packaged_study_path",
    "read_results",
    "run_sweep",
    "run_task",
    "spec_from_toml",
    "worker_info",
]


HASH_FORMAT = 1
"""Version of the hashed run description; bump it when the description changes meaning."""

TIMING_COLUMNS = (
    "solve_time_median",
    "solve_time_p90",
    "solve_time_max",
    "build_time_median",
    "run_time",
    "host",
)
"""Columns that depend on the machine and its load, not on the run's content."""

MAX_SEEDS = 1_000_000
MAX_RUNS = 1_000_000
MAX_ENCOUNTER_OBSTACLES = 100
PLACEMENT_ATTEMPTS = 1000
"""Draws tried per obstacle before the encounter is declared impossible."""
CONNECT_TIMEOUT = 60.0
"""Seconds to reach an existing scheduler and for its workers to join."""
ERROR_LENGTH = 500
"""Longest error message kept in a failed row (characters)."""

_STUDY_PACKAGE = "vompc_edu"
_STUDY_DIR = "studies"
_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")
_SCENARIO_TABLES = ("scenario", "model", "mpc", "leader", "robots", "obstacles")
_TOP_KEYS = ("study", "base", "grid", "variants", "encounters", *_SCENARIO_TABLES)
_STUDY_KEYS = ("name", "description", "seeds", "base_seed", "format")
_BASE_KEYS = ("scenario", "duration", "controller", "mpc")
_FORMATS = ("parquet", "csv")
_MPC_FIELDS = tuple(f.name for f in fields(MPCSettings) if f.name != "weights")
_WEIGHT_FIELDS = tuple(f.name for f in fields(CostWeights))


# ---------------------------------------------------------------------------------------------
# errors and small readers


class SweepSpecError(ScenarioError):
    """A malformed study: one line ``"{file}: {field}: {what is wrong}"`` (a `ValueError`)."""


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return f"string {value[:40]!r}"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, Mapping):
        return "a table"
    return f"a {type(value).__name__}"


def _closest(word: str, options: Iterable[str]) -> str | None:
    found = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return found[0] if found else None


class _Reader:
    """Type checks of raw TOML values raising `SweepSpecError` with the field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str | None, reason: str) -> None:
        raise SweepSpecError(self.source, path, reason)

    def table(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(path, f"must be a table, got {_describe(value)}")
        return dict(value)

    def keys(self, table: Mapping[str, Any], path: str, allowed: Sequence[str]) -> None:
        for key in table:
            where = field_path(path, str(key))
            if key not in allowed:
                hint = _closest(str(key), allowed)
                if hint:
                    self.fail(where, f"unknown key, did you mean {hint!r}?")
                self.fail(where, f"unknown key (allowed: {', '.join(allowed)})")

    def integer(self, value: Any, path: str, *, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"must be an integer, got {_describe(value)}")
        if not low <= value <= high:
            self.fail(path, f"must lie in {low}..{high}, got {value}")
        return int(value)

    def number(
        self,
        value: Any,
        path: str,
        *,
        low: float = -math.inf,
        high: float = math.inf,
        positive: bool = False,
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"must be a number, got {_describe(value)}")
        try:
            number = float(value)
        except OverflowError:
            self.fail(path, "must be finite")
        if not math.isfinite(number):
            self.fail(path, f"must be finite, got {number!r}")
        if positive and number <= 0:
            self.fail(path, f"must be positive, got {number!r}")
        if not low <= number <= high:
            self.fail(path, f"must lie in [{low:g}, {high:g}], got {number!r}")
        return number

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            self.fail(path, f"must be a string, got {_describe(value)}")
        if not value:
            self.fail(path, "must not be empty")
        return value

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, f"must be true or false, got {_describe(value)}")
        return value


# ---------------------------------------------------------------------------------------------
# encounters


# name -> (lower bound, upper bound, unit, strictly positive lower end)
_RANGE_LIMITS: dict[str, tuple[float, float, str]] = {
    "speed": (0.0, 5.0, "fraction of the top speed"),
    "radius": (1e-3, 1e3, "m"),
    "arrival": (0.0, 1e5, "s"),
    "distance": (1e-3, 1e6, "m"),
    "heading": (-720.0, 720.0, "deg"),
    "offset": (-1e3, 1e3, "m"),
}


@dataclass(frozen=True)
class EncounterSpec:
    """How random obstacles are drawn for each seed (module docstring for the geometry).

    Every range is `(low, high)`, drawn uniformly; `low == high` fixes the value.
    """

    count: tuple[int, int] = (1, 1)
    """Obstacles per encounter, drawn uniformly from `low..high` inclusive."""
    speed: tuple[float, float] = (0.2, 0.8)
    """Obstacle speed as a fraction of the robot model's `max_speed()`."""
    radius: tuple[float, float] = (0.2, 0.5)
    """Obstacle radius `r_obs` [m]."""
    arrival: tuple[float, float] | None = (10.0, 25.0)
    """Time `t_a` [s] at which the undisturbed obstacle reaches its aim point."""
    distance: tuple[float, float] | None = None
    """Instead of `arrival`: path length [m] from the start to the aim point, `t_a = d / s`."""
    heading: tuple[float, float] = (90.0, 270.0)
    """Direction of travel [deg] relative to the leader's at `t_a`: 180 head-on, 90 crossing
    from the right, 270 from the left, 0 from behind."""
    offset: tuple[float, float] = (-0.3, 0.3)
    """Lateral offset `delta` [m] of the aim point from the target robot's slot."""
    min_clearance: float = 1.0
    """Smallest start distance [m] between the obstacle's disc and any robot's safety disc."""
    keep_obstacles: bool = False
    """Keep the base scenario's obstacles as well (they are dropped by default)."""

    def __post_init__(self) -> None:
        lo, hi = self.count
        for name, value in (("count", lo), ("count", hi)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name} must hold integers, got {value!r}")
        if not 0 <= lo <= hi <= MAX_ENCOUNTER_OBSTACLES:
            raise ValueError(
                f"count must satisfy 0 <= low <= high <= {MAX_ENCOUNTER_OBSTACLES}, "
                f"got {self.count}"
            )
        if (self.arrival is None) == (self.distance is None):
            raise ValueError("arrival: give exactly one of arrival and distance")
        for name, (low, high, unit) in _RANGE_LIMITS.items():
            value = getattr(self, name)
            if value is None:
                continue
            a, b = value
            for x in (a, b):
                if not (isinstance(x, (int, float)) and math.isfinite(x)):
                    raise ValueError(f"{name} must hold finite numbers, got {value!r}")
                if not low <= x <= high:
                    raise ValueError(f"{name} must lie in [{low:g}, {high:g}] {unit}, got {x!r}")
            if a > b:
                raise ValueError(f"{name} must be [low, high] with low <= high, got [{a}, {b}]")
        if self.distance is not None and self.speed[0] <= 0:
            raise ValueError("speed must be positive when the encounter is set by distance")
        if not (math.isfinite(self.min_clearance) and 0 <= self.min_clearance <= 1e3):
            raise ValueError(f"min_clearance must lie in [0, 1000] m, got {self.min_clearance!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping of the fields (ranges as lists, unset ones omitted)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def place(self, scenario: Scenario, rng: np.random.Generator, vmax: float) -> list[dict]:
        """Draw the obstacles of one encounter for `scenario` (module docstring).

        Parameters
        ----------
        scenario
            The scenario whose robots' slot path is aimed at.
        rng
            The encounter's generator; draws happen in a fixed order, so one seed always
            gives the same obstacles.
        vmax
            The robot model's top speed [m/s]; obstacle speeds are fractions of it.

        Returns
        -------
        list of dict
            Per obstacle: `name`, `position`, `velocity`, `radius` (an `[[obstacles]]`
            table) and the drawn `target`, `speed_fraction`, `heading`, `arrival`,
            `offset`.
        """
        if not (math.isfinite(vmax) and vmax > 0):
            raise ValueError(f"vmax must be positive and finite, got {vmax!r}")
        n_robots = len(scenario.robots)
        starts = np.array([r.position for r in scenario.robots], dtype=float)
        safety = np.array([r.safety_radius for r in scenario.robots], dtype=float)
        offsets = np.array([r.offset for r in scenario.robots], dtype=float)
        taken = {o.name for o in scenario.obstacles} if self.keep_obstacles else set()
        count = int(rng.integers(self.count[0], self.count[1] + 1))
        placed = []
        for j in range(count):
            for _attempt in range(PLACEMENT_ATTEMPTS):
                target = int(rng.integers(n_robots))
                fraction = float(rng.uniform(*self.speed))
                heading = float(rng.uniform(*self.heading))
                radius = float(rng.uniform(*self.radius))
                when = float(rng.uniform(*(self.arrival or self.distance)))
                lateral = float(rng.uniform(*self.offset))
                speed = fraction * vmax
                t_a = when if self.arrival is not None else when / speed
                lead_v = np.asarray(scenario.leader.velocity(np.array([t_a]))[0], dtype=float)
                norm = float(np.hypot(*lead_v))
                e_r = lead_v / norm if norm > 1e-12 else np.array([1.0, 0.0])
                c, s = math.cos(math.radians(heading)), math.sin(math.radians(heading))
                e = np.array([c * e_r[0] - s * e_r[1], s * e_r[0] + c * e_r[1]])
                n = np.array([-e[1], e[0]])
                slot = np.asarray(scenario.leader.position(np.array([t_a]))[0]) + offsets[target]
                aim = slot + lateral * n
                velocity = speed * e
                start = aim - velocity * t_a
                gap = np.hypot(*(starts - start).T) - safety - radius
                if np.all(gap >= self.min_clearance):
                    break
            else:
                raise ValueError(
                    f"min_clearance: could not place obstacle {j + 1} at least "
                    f"{self.min_clearance:g} m from every robot in {PLACEMENT_ATTEMPTS} draws"
                )
            name = f"encounter{j + 1}"
            while name in taken:
                name = "_" + name
            taken.add(name)
            placed.append(
                {
                    "name": name,
                    "position": [float(x) for x in start],
                    "velocity": [float(x) for x in velocity],
                    "radius": radius,
                    "target": scenario.robots[target].name,
                    "speed_fraction": fraction,
                    "heading": heading,
                    "arrival": t_a,
                    "offset": lateral,
                }
            )
        return placed


def _parse_range(r: _Reader, value: Any, path: str, name: str) -> tuple[float, float]:
    low, high, unit = _RANGE_LIMITS[name]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value, value]
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        r.fail(path, f"must be a number or [low, high] ({unit}), got {_describe(value)}")
    a = r.number(value[0], f"{path}[0]", low=low, high=high)
    b = r.number(value[1], f"{path}[1]", low=low, high=high)
    if a > b:
        r.fail(path, f"must be [low, high] with low <= high, got [{a:g}, {b:g}]")
    return (a, b)


def _parse_encounter_value(r: _Reader, name: str, value: Any, path: str) -> Any:
    """One `[encounters]` entry, checked and converted."""
    if name == "count":
        if isinstance(value, int) and not isinstance(value, bool):
            value = [value, value]
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            r.fail(path, f"must be an integer or [low, high], got {_describe(value)}")
        a = r.integer(value[0], f"{path}[0]", low=0, high=MAX_ENCOUNTER_OBSTACLES)
        b = r.integer(value[1], f"{path}[1]", low=0, high=MAX_ENCOUNTER_OBSTACLES)
        if a > b:
            r.fail(path, f"must be [low, high] with low <= high, got [{a}, {b}]")
        return (a, b)
    if name in _RANGE_LIMITS:
        return _parse_range(r, value, path, name)
    if name == "min_clearance":
        return r.number(value, path, low=0.0, high=1e3)
    return r.boolean(value, path)


_ENCOUNTER_KEYS = tuple(f.name for f in fields(EncounterSpec))


def _build_encounters(r: _Reader, values: Mapping[str, Any], path: str) -> EncounterSpec:
    data = dict(values)
    if "distance" in data and "arrival" not in data:
        data["arrival"] = None
    try:
        return EncounterSpec(**data)
    except ValueError as exc:
        text = str(exc)
        head = text.split(" ", 1)[0].rstrip(":")
        if head in _ENCOUNTER_KEYS:
            r.fail(f"{path}.{head}", text.split(" ", 1)[1])
        r.fail(path, text)
    raise AssertionError  # pragma: no cover


# ---------------------------------------------------------------------------------------------
# the study specification


@dataclass(frozen=True)
class GridAxis:
    """One varied quantity: its column name in the results and its values, in file order."""

    key: str
    """`controller`, `duration`, an `MPCSettings` field, `weights.NAME` or
    `encounters.NAME`."""
    values: tuple[Any, ...]


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated study: the base scenario, the grid, the encounters and the seeds.

    Build with `load_spec` or `spec_from_toml`; `tasks()` lists every run as plain data.
    """

    name: str
    description: str
    base: Scenario
    controller: str
    grid: tuple[GridAxis, ...]
    encounters: EncounterSpec | None
    seeds: int
    base_seed: int
    format: str
    source: str = "<spec>"
    text: str = ""
    """The spec's TOML text (copied into the output directory)."""
    directory: Path | None = None
    """Directory of the spec file: relative `base.scenario` paths start here."""
    solver_field: str = "mpc.solver"
    """Where the solver of the runs is set, for error messages."""
    variants: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Named configurations (`[variants.NAME]`), each a set of grid keys and one value
    apiece; with variants, the grid's first axis is `variant` and every grid point takes
    its variant's values."""
    _tasks: list[dict] | None = field(default=None, repr=False)

    @property
    def n_grid(self) -> int:
        """Number of grid points (product of the axes' lengths)."""
        return math.prod(len(a.values) for a in self.grid)

    @property
    def n_runs(self) -> int:
        """Number of runs: grid points times seeds."""
        return self.n_grid * self.seeds

    def grid_points(self) -> list[dict[str, Any]]:
        """Every grid point as `{key: value}`, the last axis varying fastest."""
        keys = [a.key for a in self.grid]
        points = [
            dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(a.values for a in self.grid))
        ]
        for point in points:
            if "variant" in point:
                point.update(self.variants[point["variant"]])
        return points

    def seed_of(self, index: int) -> int:
        """The generator seed of seed index `index`: `SeedSequence(base_seed, spawn_key=(index,))`.

        Spawned sequences are independent of each other, and seed index `k` gives the same
        encounter in every grid point (common random numbers across controllers).
        """
        seq = np.random.SeedSequence(self.base_seed, spawn_key=(int(index),))
        return int(seq.generate_state(1, np.uint32)[0])

    def tasks(self) -> list[dict]:
        """Every run as a plain, picklable dict (what `run_task` takes), in run order.

        Seeds vary slowest, so a partly finished study has results for every grid point.
        Keys: `run`, `hash`, `study`, `controller`, `scenario` (TOML text), `seed_index`,
        `seed` (None without encounters), `values` (the grid point), `encounter` (the
        drawn obstacles).
        """
        if self._tasks is None:
            object.__setattr__(self, "_tasks", self._build_tasks())
        return [dict(t) for t in self._tasks]

    def _scenario_for(self, point: Mapping[str, Any]) -> tuple[Scenario, str]:
        scenario = self.base
        controller = point.get("controller", self.controller)
        if "duration" in point:
            scenario = scenario.replace(duration=point["duration"])
        mpc_changes = {k: v for k, v in point.items() if k in _MPC_FIELDS}
        weights = {k.split(".", 1)[1]: v for k, v in point.items() if k.startswith("weights.")}
        if weights:
            mpc_changes["weights"] = weights
        if mpc_changes:
            scenario = scenario.with_mpc(**mpc_changes)
        return scenario, controller

    def _encounters_for(self, point: Mapping[str, Any]) -> EncounterSpec | None:
        if self.encounters is None:
            return None
        changes = {k.split(".", 1)[1]: v for k, v in point.items() if k.startswith("encounters.")}
        if not changes:
            return self.encounters
        if "distance" in changes and "arrival" not in changes:
            changes["arrival"] = None
        if "arrival" in changes and "distance" not in changes:
            changes["distance"] = None
        return dataclasses.replace(self.encounters, **changes)

    def _build_tasks(self) -> list[dict]:
        points = self.grid_points()
        r = _Reader(self.source)
        built = []
        for point in points:
            try:
                scenario, controller = self._scenario_for(point)
                encounters = self._encounters_for(point)
            except (ScenarioError, ValueError) as exc:
                shown = ", ".join(f"{k} = {_json_value(v)}" for k, v in point.items())
                reason = exc.reason if isinstance(exc, ScenarioError) else str(exc)
                r.fail("grid", f"the grid point ({shown}) is invalid: {reason}")
            arrival = None if encounters is None else encounters.arrival
            if arrival is not None and arrival[1] >= scenario.duration:
                where = "encounters.arrival"
                if "encounters.arrival" in point or "duration" in point:
                    where = "grid"
                r.fail(
                    where,
                    f"arrival times up to {arrival[1]:g} s do not end before the "
                    f"scenario's duration ({scenario.duration:g} s)",
                )
            built.append((point, scenario, controller, encounters))
        vmax = float(self.base.build_model().max_speed()) if self.encounters else math.nan
        tasks: list[dict] = []
        seen: dict[str, int] = {}
        for s in range(self.seeds):
            seed = self.seed_of(s) if self.encounters is not None else None
            for point, scenario, controller, encounters in built:
                drawn: list[dict] = []
                run_scenario = scenario
                if encounters is not None:
                    rng = np.random.default_rng(seed)
                    try:
                        drawn = encounters.place(scenario, rng, vmax)
                    except ValueError as exc:
                        field_name, _, reason = str(exc).partition(": ")
                        r.fail(f"encounters.{field_name}", f"seed index {s}: {reason}")
                    obstacles = [
                        {k: o[k] for k in ("name", "position", "velocity", "radius")} for o in drawn
                    ]
                    if encounters.keep_obstacles:
                        obstacles = [o.to_dict() for o in scenario.obstacles] + obstacles
                    run_scenario = scenario.with_obstacles(obstacles)
                text = run_scenario.to_toml()
                task = {
                    "run": len(tasks),
                    "study": self.name,
                    "controller": controller,
                    "scenario": text,
                    "seed_index": s if self.encounters is not None else None,
                    "seed": seed,
                    "values": {k: _json_value(v) for k, v in point.items()},
                    "encounter": drawn,
                }
                task["hash"] = content_hash(task)
                if task["hash"] in seen:
                    r.fail(
                        "grid",
                        f"runs {seen[task['hash']]} and {task['run']} are identical "
                        "(two grid values describe the same run)",
                    )
                seen[task["hash"]] = task["run"]
                tasks.append(task)
        return tasks

    def solver_checks(self) -> list[tuple[str, str]]:
        """The `(backend, solver)` pairs named by the runs that use a QP solver."""
        pairs = []
        for point in self.grid_points():
            scenario, controller = self._scenario_for(point)
            if controller == "orca" or scenario.mpc.solver == "auto":
                continue
            pair = (scenario.mpc.backend, scenario.mpc.solver)
            if pair not in pairs:
                pairs.append(pair)
        return pairs

    def check_solvers(self, available: Mapping[str, Sequence[str]]) -> None:
        """Raise `SweepSpecError` when a run names a solver missing from `available`."""
        for backend, solver in self.solver_checks():
            names = list(available.get(backend, ()))
            if solver not in names:
                shown = ", ".join(names) if names else "none"
                raise SweepSpecError(
                    self.source,
                    self.solver_field,
                    f"solver {solver!r} is not installed on the workers for backend "
                    f"{backend!r} (available: {shown})",
                )


def _json_value(value: Any) -> Any:
    """A grid value as plain JSON data (tuples become lists)."""
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    return value


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def content_hash(task: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a run's full description, independent of how the study spelled it.

    The description is the scenario as `scenario_from_toml` reads back its TOML text (so
    `tau = 5` and `tau = 5.0` agree, and every default is written out), without its
    free-text description, plus the controller kind and the seed. The study's name, the
    run's index and the order of the grid's keys do not enter.
    """
    from vompc_edu.scenario import scenario_from_toml

    scenario = scenario_from_toml(task["scenario"], "<run>").to_dict()
    scenario["scenario"].pop("description", None)
    description = {
        "format": HASH_FORMAT,
        "controller": task["controller"],
        "seed": task.get("seed"),
        "scenario": scenario,
    }
    return hashlib.sha256(_canonical(description).encode()).hexdigest()


def _study_dir() -> Any:
    return resources.files(_STUDY_PACKAGE).joinpath(_STUDY_DIR)


def list_studies() -> list[tuple[str, str]]:
    """`(name, description)` of every packaged study, sorted by name."""
    out = []
    for entry in sorted(_study_dir().iterdir(), key=lambda e: e.name):
        if not entry.name.endswith(".toml"):
            continue
        try:
            data = tomllib.loads(entry.read_text("utf-8"))
            description = str(data.get("study", {}).get("description", ""))
        except (OSError, ValueError):
            description = ""
        out.append((entry.name[: -len(".toml")], description))
    return out


def packaged_study_path(name: str) -> Path:
    """Path of the packaged study `name` (`"encounters"`); `SweepSpecError` listing them if none."""
    names = [n for n, _ in list_studies()]
    if name not in names:
        hint = _closest(name, names)
        more = f"; did you mean {hint!r}?" if hint else ""
        raise SweepSpecError(
            None, None, f"unknown study {name!r} (packaged: {', '.join(names)}){more}"
        )
    return Path(str(_study_dir().joinpath(f"{name}.toml")))


def load_spec(name_or_path: str | os.PathLike[str]) -> SweepSpec:
    """Load a packaged study by name (`"encounters"`) or a study file by path.

    A string is a path when it ends in `.toml` or contains a path separator.

    Raises
    ------
    SweepSpecError
        With the file and the offending field in its one-line message.
    """
    text_path = os.fspath(name_or_path)
    as_path = text_path.endswith(".toml") or "/" in text_path or os.sep in text_path
    if isinstance(name_or_path, os.PathLike) or as_path:
        path = Path(text_path)
        source = text_path
    else:
        path = packaged_study_path(text_path)
        source = path.name
    text = read_toml_file(path, source, SweepSpecError, "study file")
    return spec_from_toml(text, source, directory=path.parent)


def spec_from_toml(
    text: str | bytes, source: str = "<spec>", directory: Path | None = None
) -> SweepSpec:
    """Parse and validate a study's TOML text.

    Parameters
    ----------
    text
        The study file's content (str, or bytes that must be UTF-8).
    source
        File name shown in error messages.
    directory
        Where relative `base.scenario` paths are resolved (the current directory if None).

    Raises
    ------
    SweepSpecError
        For text that is not UTF-8, invalid TOML or any invalid field: one line
        ``"source: field: reason"``.
    """
    source = _one_line(source) or "<spec>"
    data = parse_toml_text(text, source, SweepSpecError)
    text = text if isinstance(text, str) else bytes(text).decode("utf-8-sig")
    try:
        return _spec_from_dict(data, source, text, directory)
    except SweepSpecError:
        raise
    except ScenarioError as exc:
        raise SweepSpecError(exc.source or source, exc.field, exc.reason) from None
    except RecursionError:
        raise SweepSpecError(source, None, "input is nested too deeply") from None
    except Exception as exc:  # a safety net: a malformed study must never surface as a traceback
        raise SweepSpecError(
            source, None, f"internal error while validating ({type(exc).__name__}: {exc})"
        ) from exc


def _spec_from_dict(data: dict, source: str, text: str, directory: Path | None) -> SweepSpec:
    r = _Reader(source)
    r.keys(data, "", _TOP_KEYS)
    if "study" not in data:
        r.fail("study", "missing required table [study]")
    study = r.table(data["study"], "study")
    r.keys(study, "study", _STUDY_KEYS)
    if "name" not in study:
        r.fail("study.name", "missing required key")
    name = r.string(study["name"], "study.name")
    if not _NAME_RE.fullmatch(name) or len(name) > 100:
        r.fail("study.name", f"must be letters, digits, '-' or '_' (at most 100), got {name!r}")
    description = study.get("description", "")
    if not isinstance(description, str):
        r.fail("study.description", f"must be a string, got {_describe(description)}")
    seeds = r.integer(study.get("seeds", 1), "study.seeds", low=1, high=MAX_SEEDS)
    base_seed = r.integer(study.get("base_seed", 0), "study.base_seed", low=0, high=2**63 - 1)
    fmt = r.string(study.get("format", "parquet"), "study.format")
    if fmt not in _FORMATS:
        r.fail("study.format", f"must be one of {', '.join(_FORMATS)}, got {fmt!r}")

    base = r.table(data.get("base", {}), "base")
    r.keys(base, "base", _BASE_KEYS)
    inline = {k: data[k] for k in _SCENARIO_TABLES if k in data}
    if "scenario" in base and inline:
        first = next(iter(inline))
        r.fail(first, "the base scenario is named in base.scenario; do not also write it inline")
    if "scenario" in base:
        ref = r.string(base["scenario"], "base.scenario")
        try:
            if ref.endswith(".toml") or "/" in ref or os.sep in ref:
                path = Path(ref)
                if not path.is_absolute() and directory is not None:
                    path = Path(directory) / path
                scenario = load_scenario(path)
            else:
                scenario = load_scenario(ref)
        except ScenarioError as exc:
            r.fail("base.scenario", str(exc))
        mpc_path = "mpc"
    elif inline:
        scenario = scenario_from_dict(inline, source)
        mpc_path = "mpc"
    else:
        r.fail("base.scenario", "missing: name a scenario here or write its tables inline")
    if "duration" in base:
        duration = r.number(base["duration"], "base.duration", positive=True)
        try:
            scenario = scenario.replace(duration=duration)
        except ScenarioError as exc:
            r.fail("base.duration", exc.reason)
    controller = r.string(base.get("controller", "vompc"), "base.controller")
    if controller not in CONTROLLER_KINDS:
        r.fail("base.controller", _unknown(controller, CONTROLLER_KINDS, "controller"))
    if "mpc" in base:
        changes = r.table(base["mpc"], "base.mpc")
        r.keys(changes, "base.mpc", (*_MPC_FIELDS, "weights"))
        for key, value in list(changes.items()):
            if key == "weights":
                w = r.table(value, "base.mpc.weights")
                r.keys(w, "base.mpc.weights", _WEIGHT_FIELDS)
                changes[key] = {k: r.number(v, f"base.mpc.weights.{k}") for k, v in w.items()}
            else:
                changes[key] = _mpc_value(r, key, value, f"base.mpc.{key}")
        try:
            scenario = scenario.with_mpc(**changes)
        except ScenarioError as exc:
            r.fail(f"base.{exc.field}" if exc.field else "base.mpc", exc.reason)
        mpc_path = "base.mpc"

    encounters = None
    if "encounters" in data:
        table = r.table(data["encounters"], "encounters")
        r.keys(table, "encounters", _ENCOUNTER_KEYS)
        if "arrival" in table and "distance" in table:
            r.fail("encounters.distance", "give either arrival or distance, not both")
        values = {k: _parse_encounter_value(r, k, v, f"encounters.{k}") for k, v in table.items()}
        encounters = _build_encounters(r, values, "encounters")
    if seeds > 1 and encounters is None:
        r.fail(
            "study.seeds",
            f"must be 1 without an [encounters] table (every run is deterministic), got {seeds}",
        )

    grid = _parse_grid(r, data.get("grid", {}), scenario, encounters)
    variants: dict[str, dict[str, Any]] = {}
    if "variants" in data:
        variants = _parse_variants(r, data["variants"], scenario, encounters, grid)
        grid = (GridAxis("variant", tuple(variants)), *grid)
    keys = [a.key for a in grid]
    keys += [k for v in variants.values() for k in v]
    solver_field = "grid.solver" if "solver" in keys else f"{mpc_path}.solver"
    if "backend" in keys and "solver" not in keys:
        solver_field = "grid.backend"
    spec = SweepSpec(
        name=name,
        description=description,
        base=scenario,
        controller=controller,
        grid=grid,
        encounters=encounters,
        seeds=seeds,
        base_seed=base_seed,
        format=fmt,
        source=source,
        text=text,
        directory=directory,
        solver_field=solver_field,
        variants=variants,
    )
    if spec.n_runs > MAX_RUNS:
        r.fail("grid", f"describes {spec.n_runs} runs, more than {MAX_RUNS}")
    return spec


def _mpc_kind(name: str) -> str:
    f = next(f for f in fields(MPCSettings) if f.name == name)
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float) or default is None:
        return "number"
    if isinstance(default, str):
        return "string"
    return "strings"


def _mpc_value(r: _Reader, name: str, value: Any, path: str) -> Any:
    """An `MPCSettings` field's value from TOML, type-checked by the field's default."""
    kind = _mpc_kind(name)
    if kind == "bool":
        return r.boolean(value, path)
    if kind == "int":
        return r.integer(value, path, low=0, high=10**6)
    if kind == "number":
        return r.number(value, path)
    if kind == "string":
        return r.string(value, path)
    if not isinstance(value, list):
        r.fail(path, f"must be an array of strings, got {_describe(value)}")
    return tuple(r.string(v, f"{path}[{k}]") for k, v in enumerate(value))


def _unknown(value: str, known: Sequence[str], what: str) -> str:
    hint = _closest(value, known)
    more = f"; did you mean {hint!r}?" if hint else ""
    return f"unknown {what} {value!r} (known: {', '.join(known)}){more}"


def _grid_values(r: _Reader, raw: Any, path: str) -> list[Any]:
    if not isinstance(raw, list):
        r.fail(path, f"must be an array of values, got {_describe(raw)}")
    if not raw:
        r.fail(path, "must list at least one value")
    for k, value in enumerate(raw):
        for j in range(k):
            if raw[j] == value and type(raw[j]) is type(value):
                r.fail(f"{path}[{k}]", f"repeats {path}[{j}]")
    return raw


def _parse_grid(
    r: _Reader, raw: Any, base: Scenario, encounters: EncounterSpec | None
) -> tuple[GridAxis, ...]:
    table = r.table(raw, "grid")
    allowed = ("controller", "duration", *_MPC_FIELDS, "weights", "encounters")
    r.keys(table, "grid", allowed)
    axes: list[GridAxis] = []
    for key, value in table.items():
        path = f"grid.{key}"
        if key == "weights":
            sub = r.table(value, path)
            r.keys(sub, path, _WEIGHT_FIELDS)
            for wkey, wraw in sub.items():
                wpath = f"{path}.{wkey}"
                vals = []
                for k, v in enumerate(_grid_values(r, wraw, wpath)):
                    vals.append(r.number(v, f"{wpath}[{k}]"))
                    try:
                        base.with_mpc(weights={wkey: vals[-1]})
                    except ScenarioError as exc:
                        r.fail(f"{wpath}[{k}]", exc.reason)
                axes.append(GridAxis(f"weights.{wkey}", tuple(vals)))
        elif key == "encounters":
            if encounters is None:
                r.fail(path, "varies the encounters, but the study has no [encounters] table")
            sub = r.table(value, path)
            r.keys(sub, path, _ENCOUNTER_KEYS)
            for ekey, eraw in sub.items():
                epath = f"{path}.{ekey}"
                vals = []
                for k, v in enumerate(_grid_values(r, eraw, epath)):
                    parsed = _parse_encounter_value(r, ekey, v, f"{epath}[{k}]")
                    changes = {ekey: parsed}
                    if ekey == "distance":
                        changes["arrival"] = None
                    elif ekey == "arrival":
                        changes["distance"] = None
                    try:
                        dataclasses.replace(encounters, **changes)
                    except ValueError as exc:
                        r.fail(f"{epath}[{k}]", str(exc))
                    vals.append(parsed)
                axes.append(GridAxis(f"encounters.{ekey}", tuple(vals)))
        elif key == "controller":
            vals = _grid_values(r, value, path)
            for k, v in enumerate(vals):
                kind = r.string(v, f"{path}[{k}]")
                if kind not in CONTROLLER_KINDS:
                    r.fail(f"{path}[{k}]", _unknown(kind, CONTROLLER_KINDS, "controller"))
            axes.append(GridAxis(key, tuple(vals)))
        elif key == "duration":
            vals = [
                r.number(v, f"{path}[{k}]", positive=True)
                for k, v in enumerate(_grid_values(r, value, path))
            ]
            for k, v in enumerate(vals):
                try:
                    base.replace(duration=v)
                except ScenarioError as exc:
                    r.fail(f"{path}[{k}]", exc.reason)
            axes.append(GridAxis(key, tuple(vals)))
        else:
            vals = []
            for k, v in enumerate(_grid_values(r, value, path)):
                v = _mpc_value(r, key, v, f"{path}[{k}]")
                try:
                    checked = base.with_mpc(**{key: v}).mpc
                except ScenarioError as exc:
                    r.fail(f"{path}[{k}]", exc.reason)
                got = getattr(checked, key)
                vals.append(list(got) if isinstance(got, tuple) else got)
            axes.append(GridAxis(key, tuple(vals)))
    return tuple(axes)


def _parse_variants(
    r: _Reader,
    raw: Any,
    base: Scenario,
    encounters: EncounterSpec | None,
    grid: tuple[GridAxis, ...],
) -> dict[str, dict[str, Any]]:
    """`[variants.NAME]` tables: each holds grid keys with one value apiece (not arrays).

    A variant is read as a one-point grid (`_parse_grid`), so its values are checked as
    the grid's are; a key may not also be a grid axis, where the two would disagree.
    """
    table = r.table(raw, "variants")
    if not table:
        r.fail("variants", "must name at least one variant")
    axes = {a.key for a in grid}
    out: dict[str, dict[str, Any]] = {}
    for name, body in table.items():
        path = f"variants.{name}"
        if not _NAME_RE.fullmatch(name) or len(name) > 100:
            r.fail(path, "a variant's name must be letters, digits, '-' or '_' (at most 100)")
        body = r.table(body, path)
        as_grid = {}
        for key, value in body.items():
            if isinstance(value, dict):
                as_grid[key] = {k: [v] for k, v in value.items()}
            else:
                as_grid[key] = [value]
        try:
            parsed = _parse_grid(r, as_grid, base, encounters)
        except SweepSpecError as exc:  # re-rooted: the grid's path is the variant's
            where = (exc.field or "grid").replace("[0]", "")
            where = path + where[len("grid") :] if where.startswith("grid") else where
            raise SweepSpecError(exc.source, where, exc.reason) from None
        values = {a.key: a.values[0] for a in parsed}
        for key in values:
            if key in axes:
                r.fail(f"{path}.{key}", f"is also a grid axis (grid.{key}); set it in one place")
        out[name] = values
    return out


# ---------------------------------------------------------------------------------------------
# one run (executed on a worker)


def _package_version() -> str:
    from vompc_edu import __version__

    return __version__


def worker_info() -> dict[str, Any]:
    """What a worker offers: package version, host, and installed solvers per backend."""
    from vompc_edu.backends import available_solvers

    return {
        "version": _package_version(),
        "host": socket.gethostname(),
        "python": sys.version.split()[0],
        "solvers": {b: list(available_solvers(b)) for b in ("direct", "qpsolvers", "cvxpy")},
    }


def _mean(values: Any) -> float | None:
    vals = [v for v in (values or []) if v is not None]
    return float(np.mean(vals)) if vals else None


def _max(values: Any) -> float | None:
    vals = [v for v in (values or []) if v is not None]
    return float(np.max(vals)) if vals else None


def _flatten_metrics(metrics: dict, log_arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """One row's metric columns from `Metrics.to_dict()` (per-robot lists: mean and max)."""
    fb = metrics.get("fallback_counts", {})
    solvers = [s for s in np.asarray(log_arrays["solver"]).reshape(-1).tolist() if s]
    status = metrics.get("status_counts", {})
    out = {
        "simulated_time": metrics["duration"],
        "collisions": metrics["collisions"],
        "collided": bool(metrics["collisions"] > 0),
        "obstacle_collisions": metrics["obstacle_collisions"],
        "robot_collisions": metrics["robot_collisions"],
        "collision_samples": metrics["collision_samples"],
        "min_obstacle_clearance": metrics["min_obstacle_clearance"],
        "min_robot_distance": metrics["min_robot_distance"],
        "min_robot_clearance": metrics["min_robot_clearance"],
    }
    for name in ("mean_tracking_error", "final_tracking_error", "final_formation_error"):
        out[name] = _mean(metrics[name])
        out[f"{name}_max"] = _max(metrics[name])
    out.update(
        {
            "mean_shape_error": metrics["mean_shape_error"],
            "max_shape_error": metrics["max_shape_error"],
            "encounter_samples": metrics["encounter_samples"],
            "encounter_mean_shape_error": metrics["encounter_mean_shape_error"],
            "encounter_max_shape_error": metrics["encounter_max_shape_error"],
            "max_abs_input": metrics["max_abs_input"],
            "input_bound": metrics["input_bound"],
            "slack_total": metrics["slack_total"],
            "slack_max": metrics["slack_max"],
            "steps_with_slack": metrics["steps_with_slack"],
            "fallbacks": metrics["fallbacks"],
            "fallback_backend": fb.get("backend", 0),
            "fallback_shifted_plan": fb.get("shifted_plan", 0),
            "fallback_brake": fb.get("brake", 0),
            "robot_steps": int(sum(status.values())),
            "robot_steps_solved": int(status.get("solved", 0)),
            "status_counts": _canonical(dict(sorted(status.items()))),
            "solver_used": Counter(solvers).most_common(1)[0][0] if solvers else "",
            "solve_time_median": metrics["solve_time_median"],
            "solve_time_p90": metrics["solve_time_p90"],
            "solve_time_max": metrics["solve_time_max"],
            "build_time_median": metrics["build_time_median"],
        }
    )
    return out


def _encounter_columns(drawn: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    fractions = [o["speed_fraction"] for o in drawn]
    return {
        "obstacles": len(drawn),
        "obstacle_speed_fraction": max(fractions) if fractions else None,
        "obstacle_speed_fraction_min": min(fractions) if fractions else None,
        "obstacle_speed": max(float(np.hypot(*o["velocity"])) for o in drawn) if drawn else None,
        "obstacle_radius_max": max(o["radius"] for o in drawn) if drawn else None,
        "encounter": _canonical(drawn) if drawn else "",
    }


def _base_row(task: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(task, Mapping):
        task = {}
    row = {
        "run": task.get("run"),
        "hash": task.get("hash", ""),
        "study": task.get("study", ""),
        "scenario": "",
        "controller": task.get("controller", ""),
        "seed_index": task.get("seed_index"),
        "seed": task.get("seed"),
    }
    for key, value in dict(task.get("values", {})).items():
        row[key] = _canonical(value) if isinstance(value, (list, dict)) else value
    row.update(_encounter_columns(task.get("encounter", ())))
    return row


def _error_line(exc: BaseException) -> str:
    text = _one_line(exc)
    line = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return line[:ERROR_LENGTH]


def failed_row(task: Mapping[str, Any], exc: BaseException, run_time: float = math.nan) -> dict:
    """The row of a run that raised: `status = "failed"`, the error on one line."""
    row = _base_row(task)
    row.update({"status": "failed", "error": _error_line(exc), "run_time": run_time})
    row.update({"host": socket.gethostname(), "version": _package_version()})
    return row


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Execute one run and return its row; never raises for a failing run.

    Parameters
    ----------
    task
        One entry of `SweepSpec.tasks()`: plain data, so it can travel to a remote worker.

    Returns
    -------
    dict
        The varied values, the seed, the encounter summary, `status` (`"ok"` or
        `"failed"`), `error` (one line, empty when ok), the closed-loop metrics, `run_time`
        [s] (wall time of the run on its worker), `host` and the package `version`.
    """
    t0 = time.perf_counter()
    try:
        from vompc_edu.metrics import compute_metrics
        from vompc_edu.scenario import scenario_from_toml
        from vompc_edu.sim import Simulation

        row = _base_row(task)
        scenario = scenario_from_toml(task["scenario"], f"run {task.get('run')}")
        row["scenario"] = scenario.name
        log = Simulation(scenario, task["controller"]).run()
        metrics = compute_metrics(log).to_dict()
        row.update({"status": "ok", "error": ""})
        row.update(_flatten_metrics(metrics, log.arrays()))
    except Exception as exc:  # a failing run is a result, never a lost task
        return failed_row(task, exc, time.perf_counter() - t0)
    row.update(
        {
            "run_time": time.perf_counter() - t0,
            "host": socket.gethostname(),
            "version": _package_version(),
        }
    )
    return row


# ---------------------------------------------------------------------------------------------
# results on disk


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


def _normalise(df):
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
        if fmt not in _FORMATS:
            raise ValueError(f"fmt must be one of {', '.join(_FORMATS)}, got {fmt!r}")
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
        self._write(_normalise(pd.DataFrame(list(rows))), self.parts / name)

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
        frames = [_normalise(f) for f in frames if len(f)]
        if not frames:
            return pd.DataFrame(
                {"hash": pd.Series(dtype="string"), "status": pd.Series(dtype="string")}
            )
        df = pd.concat(frames, ignore_index=True)
        order = (df["status"] == "ok").astype(int)
        df = df.iloc[np.argsort(order.to_numpy(), kind="stable")]
        df = df.drop_duplicates("hash", keep="last")
        return _normalise(df.sort_values("run", kind="stable").reset_index(drop=True))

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
    d = Path(directory)
    for fmt in _FORMATS:
        store = ResultStore.__new__(ResultStore)
        store.directory, store.format, store.parts, store._counter = d, fmt, d / "parts", 0
        if store.path.exists() or store.part_files():
            return store.read()
    raise FileNotFoundError(f"{d}: no results.parquet or results.csv")


# ---------------------------------------------------------------------------------------------
# running a sweep


class _Writer:
    """Buffers finished rows and appends them to the store by count or by age."""

    def __init__(self, store: ResultStore, rows: int, seconds: float) -> None:
        self.store, self.rows, self.seconds = store, max(1, int(rows)), float(seconds)
        self.buffer: list[dict] = []
        self.last = time.monotonic()
        self.failed = 0
        self.written = 0

    def add(self, row: dict) -> None:
        self.buffer.append(row)
        self.failed += row.get("status") != "ok"
        if len(self.buffer) >= self.rows or time.monotonic() - self.last >= self.seconds:
            self.flush()

    def flush(self) -> None:
        if self.buffer:
            self.store.append(self.buffer)
            self.written += len(self.buffer)
            self.buffer = []
        self.last = time.monotonic()


def execute_tasks(
    tasks: Sequence[Mapping[str, Any]],
    store: ResultStore,
    client=None,
    *,
    progress: bool = True,
    description: str = "sweep",
    flush_rows: int = 50,
    flush_seconds: float = 5.0,
) -> tuple[int, int]:
    """Run `tasks` (on a `distributed.Client`, or one by one here when `client` is None).

    Rows are appended to `store` as they finish, at least every `flush_rows` rows or
    `flush_seconds` [s]; on an interrupt the finished rows are written before it propagates.
    A task whose future errors (a worker lost, say) is recorded as failed with that error.

    Returns
    -------
    tuple of int
        `(rows written, of which failed)`.
    """
    from tqdm import tqdm

    writer = _Writer(store, flush_rows, flush_seconds)
    bar = tqdm(
        total=len(tasks),
        desc=description,
        unit="run",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    futures: list = []
    try:
        if client is None:
            for task in tasks:
                writer.add(run_task(task))
                bar.update(1)
                bar.set_postfix(failed=writer.failed)
        elif tasks:
            from distributed import as_completed

            token = uuid.uuid4().hex[:8]
            keys = [f"vompc-run-{t['hash'][:16]}-{token}" for t in tasks]
            by_key = dict(zip(keys, tasks, strict=True))
            futures = client.map(run_task, list(tasks), key=keys, pure=False)
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as exc:  # the task never returned: still a row
                    row = failed_row(by_key[future.key], exc)
                writer.add(row)
                future.release()
                bar.update(1)
                bar.set_postfix(failed=writer.failed)
    finally:
        writer.flush()
        bar.close()
        if futures and client is not None:
            with contextlib.suppress(Exception):
                client.cancel([f for f in futures if not f.done()])
    return writer.written, writer.failed


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None, timeout: float) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(
                f"cannot reach the Dask scheduler at {scheduler}: {_one_line(exc)}"
            ) from None
        try:
            try:
                client.wait_for_workers(max(1, workers or 1), timeout=timeout)
            except TimeoutError:
                raise ConnectionError(
                    f"fewer than {max(1, workers or 1)} workers joined the scheduler at "
                    f"{scheduler} within {timeout:g} s"
                ) from None
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


@dataclass(frozen=True)
class SweepSummary:
    """What one invocation of `run_sweep` did."""

    directory: Path
    results: Path
    total: int
    """Runs in the study."""
    skipped: int
    """Runs already present (succeeded) and not repeated."""
    ran: int
    """Runs executed now."""
    failed: int
    """Of those, runs that failed."""
    remaining: int
    """Runs of the study without a succeeded row (failed ones, and any beyond a `limit`)."""
    wall_time: float
    """[s] from start to the consolidated table."""
    extra: int
    """Rows in the table that no run of this study describes (from an earlier version of
    it); they are kept."""
    workers: int
    scheduler: str


def _default_workers(n_tasks: int) -> int:
    return max(1, min(os.cpu_count() or 1, n_tasks))


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    limit: int | None = None,
    fmt: str | None = None,
    flush_rows: int = 50,
    flush_seconds: float = 5.0,
    connect_timeout: float | None = None,
) -> SweepSummary:
    """Run every missing run of `spec` and write the table into `out_dir`.

    Parameters
    ----------
    spec
        The study.
    out_dir
        Output directory (created): `results.parquet` or `.csv`, `spec.toml` (the study),
        `base_scenario.toml` (its base scenario with every setting), `sweep.json` (history).
    scheduler
        Address of a running Dask scheduler (`tcp://host:8786`); None starts a
        `LocalCluster` on this machine and stops it at the end.
    workers
        Local cluster: number of worker processes (default: CPUs, at most the runs).
        Existing cluster: wait until this many workers have joined. `0` runs everything
        one by one in this process, without Dask (for debugging).
    progress
        Show a progress bar on standard error.
    limit
        Run at most this many of the missing runs.
    fmt
        `"parquet"` or `"csv"`; the study's `format` by default.
    flush_rows, flush_seconds
        Append finished rows to disk at least this often.
    connect_timeout
        [s] to reach an existing scheduler and its workers (`CONNECT_TIMEOUT` if None).
    """
    t0 = time.perf_counter()
    if connect_timeout is None:
        connect_timeout = CONNECT_TIMEOUT
    if workers is not None and (isinstance(workers, bool) or int(workers) < 0):
        raise ValueError(f"workers must be a non-negative integer, got {workers!r}")
    if limit is not None and int(limit) < 0:
        raise ValueError(f"limit must be non-negative, got {limit!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out, fmt or spec.format)
    existing = store.consolidate()
    done = set(existing.loc[existing["status"] == "ok", "hash"].tolist())
    tasks = spec.tasks()
    pending = [t for t in tasks if t["hash"] not in done]
    skipped = len(tasks) - len(pending)
    if limit is not None:
        pending = pending[: int(limit)]
    (out / "spec.toml").write_text(spec.text or "", encoding="utf-8")
    (out / "base_scenario.toml").write_text(spec.base.to_toml(), encoding="utf-8")
    mode = "in-process" if workers == 0 else (scheduler or "local")
    n_workers = 0
    ran = failed = 0
    if pending:
        with _sigterm_as_interrupt(), _consolidate_on_interrupt(store):
            n_workers, ran, failed = _run_pending(
                spec,
                pending,
                store,
                scheduler,
                workers,
                progress,
                flush_rows,
                flush_seconds,
                connect_timeout,
            )
    table = store.consolidate()
    ok = set(table.loc[table["status"] == "ok", "hash"].tolist())
    remaining = sum(1 for t in tasks if t["hash"] not in ok)
    extra = len(set(table["hash"]) - {t["hash"] for t in tasks})
    wall = time.perf_counter() - t0
    summary = SweepSummary(
        out, store.path, len(tasks), skipped, ran, failed, remaining, wall, extra, n_workers, mode
    )
    _append_history(out / "sweep.json", spec, summary)
    return summary


def _run_pending(
    spec: SweepSpec,
    pending: list[dict],
    store: ResultStore,
    scheduler: str | None,
    workers: int | None,
    progress: bool,
    flush_rows: int,
    flush_seconds: float,
    connect_timeout: float,
) -> tuple[int, int, int]:
    """Check the solvers where the runs execute, then run; `(workers, ran, failed)`."""
    options = {
        "progress": progress,
        "description": spec.name,
        "flush_rows": flush_rows,
        "flush_seconds": flush_seconds,
    }
    if workers == 0:
        spec.check_solvers(worker_info()["solvers"])
        return (0, *execute_tasks(pending, store, None, **options))
    n = workers if (workers or scheduler) else _default_workers(len(pending))
    with _dask_client(scheduler, n, connect_timeout) as client:
        info = client.submit(worker_info, pure=False).result()
        spec.check_solvers(info["solvers"])
        if info["version"] != _package_version():
            print(
                f"vompc: warning: workers run vompc-edu {info['version']}, "
                f"this process {_package_version()}",
                file=sys.stderr,
            )
        n_workers = len(client.scheduler_info().get("workers", {}))
        return (n_workers, *execute_tasks(pending, store, client, **options))


@contextlib.contextmanager
def _consolidate_on_interrupt(store: ResultStore) -> Iterator[None]:
    """After Ctrl-C, merge what finished into the results table before giving up."""
    try:
        yield
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            store.consolidate()
        raise


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C, so finished rows are written before the process ends."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _append_history(path: Path, spec: SweepSpec, s: SweepSummary) -> None:
    try:
        data = json.loads(path.read_text("utf-8")) if path.exists() else {}
    except (OSError, ValueError):
        data = {}
    history = data.get("history", []) if isinstance(data, dict) else []
    history.append(
        {
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "total": s.total,
            "skipped": s.skipped,
            "ran": s.ran,
            "failed": s.failed,
            "wall_time": round(s.wall_time, 3),
            "workers": s.workers,
            "scheduler": s.scheduler,
            "host": socket.gethostname(),
            "version": _package_version(),
        }
    )
    data = {
        "study": spec.name,
        "description": spec.description,
        "runs": spec.n_runs,
        "results": s.results.name,
        "history": history,
    }
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
