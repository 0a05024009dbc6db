"""Reading a study (format: `docs/sweeps.md`) into a `SweepSpec`, and listing its runs.

A study names a base scenario and what varies: a Cartesian grid over the controller kind,
the scenario's duration, any `MPCSettings` field or cost weight and the encounter parameters,
named variants, times a number of seeds. Every value is checked where it is read, by the
records that hold it (`Scenario.with_mpc`, `EncounterSpec`), and reported where the study
wrote it: ``study.toml: grid.dt[1]: must be positive, got -0.5``.
"""

from __future__ import annotations

import itertools
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, MAX_NAME_LENGTH, InputError, one_line, within
from vompc_edu.controllers import CONTROLLER_KINDS
from vompc_edu.scenario import Scenario, load_scenario, scenario_from_dict
from vompc_edu.scenario.resources import Packaged, is_path, parse_toml_text, read_toml_file
from vompc_edu.settings import CostWeights, MPCSettings

from .encounters import ENCOUNTER_KEYS, EncounterSpec
from .store import FORMATS
from .task import content_hash, json_value

__all__ = [
    "MAX_RUNS",
    "MAX_SEEDS",
    "PACKAGED_STUDIES",
    "GridAxis",
    "SweepSpec",
    "SweepSpecError",
    "list_studies",
    "load_spec",
    "packaged_study_path",
    "spec_from_toml",
]

SweepSpecError = InputError
"""A malformed study: the package's one input error, ``"{file}: {field}: {reason}"``."""

MAX_SEEDS = int(BOUNDS["seeds"].high)
"""Most seeds of a study (`BOUNDS["seeds"]`)."""
MAX_RUNS = int(BOUNDS["runs"].high)
"""Most runs of a study (`BOUNDS["runs"]`)."""

PACKAGED_STUDIES = Packaged("studies", "study", "study")
"""The study files shipped in ``vompc_edu/studies``."""

_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")
_SCENARIO_TABLES = ("scenario", "model", "mpc", "leader", "robots", "obstacles")
_TOP_KEYS = ("study", "base", "grid", "variants", "encounters", *_SCENARIO_TABLES)
_STUDY_KEYS = ("name", "description", "seeds", "base_seed", "format")
_BASE_KEYS = ("scenario", "duration", "controller", "mpc")
_MPC_FIELDS = tuple(f.name for f in fields(MPCSettings) if f.name != "weights")
_WEIGHT_FIELDS = tuple(f.name for f in fields(CostWeights))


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
        tasks = self._tasks
        if tasks is None:
            tasks = self._build_tasks()
            object.__setattr__(self, "_tasks", tasks)
        return [dict(t) for t in tasks]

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
        return self.encounters.with_changes(**changes) if changes else self.encounters

    def _build_tasks(self) -> list[dict]:
        points = self.grid_points()

        def fail(path: str, reason: str) -> None:
            raise InputError(path, reason, self.source)

        built = []
        for point in points:
            try:
                scenario, controller = self._scenario_for(point)
                encounters = self._encounters_for(point)
            except InputError as exc:
                shown = ", ".join(f"{k} = {json_value(v)}" for k, v in point.items())
                fail("grid", f"the grid point ({shown}) is invalid: {exc.reason}")
            arrival = None if encounters is None else encounters.arrival
            if arrival is not None and arrival[1] >= scenario.duration:
                where = "encounters.arrival"
                if "encounters.arrival" in point or "duration" in point:
                    where = "grid"
                fail(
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
                    except InputError as exc:
                        where = f"encounters.{exc.field}" if exc.field else "encounters"
                        fail(where, f"seed index {s}: {exc.reason}")
                    obstacles = [
                        {k: o[k] for k in ("name", "position", "velocity", "radius")} for o in drawn
                    ]
                    if encounters.keep_obstacles:
                        obstacles = [o.to_dict() for o in scenario.obstacles] + obstacles
                    run_scenario = scenario.with_obstacles(obstacles)
                text = run_scenario.to_toml()
                task: dict[str, Any] = {
                    "run": len(tasks),
                    "study": self.name,
                    "controller": controller,
                    "scenario": text,
                    "seed_index": s if self.encounters is not None else None,
                    "seed": seed,
                    "values": {k: json_value(v) for k, v in point.items()},
                    "encounter": drawn,
                }
                task["hash"] = content_hash(task)
                if task["hash"] in seen:
                    fail(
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
        """Raise `InputError` when a run names a solver missing from `available`."""
        for backend, solver in self.solver_checks():
            names = list(available.get(backend, ()))
            if solver not in names:
                shown = ", ".join(names) if names else "none"
                raise InputError(
                    self.solver_field,
                    f"solver {solver!r} is not installed on the workers for backend "
                    f"{backend!r} (available: {shown})",
                    self.source,
                )


def list_studies() -> list[tuple[str, str]]:
    """`(name, description)` of every packaged study, sorted by name."""
    return PACKAGED_STUDIES.listing()


def packaged_study_path(name: str) -> Path:
    """Path of the packaged study `name` (`"encounters"`); `InputError` listing them if none."""
    return PACKAGED_STUDIES.path(name)


def load_spec(name_or_path: str | os.PathLike[str]) -> SweepSpec:
    """Load a packaged study by name (`"encounters"`) or a study file by path.

    A string is a path when it ends in `.toml` or contains a path separator.

    Raises
    ------
    InputError
        With the file and the offending field in its one-line message.
    """
    if is_path(name_or_path):
        source = os.fspath(name_or_path)
        path = Path(source)
    else:
        path = packaged_study_path(os.fspath(name_or_path))
        source = path.name
    text = read_toml_file(path, source, "study file")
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
    InputError
        For text that is not UTF-8, invalid TOML or any invalid field: one line
        ``"source: field: reason"``.
    """
    source = one_line(source) or "<spec>"
    data = parse_toml_text(text, source)
    text = text if isinstance(text, str) else bytes(text).decode("utf-8-sig")
    try:
        with within(None, source):
            return _spec_from_dict(data, source, text, directory)
    except InputError:
        raise
    except RecursionError:
        raise InputError(None, "input is nested too deeply", source) from None
    except Exception as exc:  # a safety net: a malformed study must never surface as a traceback
        raise InputError(
            None, f"internal error while validating ({type(exc).__name__}: {exc})", source
        ) from exc


def _study_name(value: Any, field: str) -> str:
    name = checks.text(value, field)
    if not _NAME_RE.fullmatch(name) or len(name) > MAX_NAME_LENGTH:
        raise InputError(
            field,
            f"must be letters, digits, '-' or '_' (at most {MAX_NAME_LENGTH}), got {name!r}",
        )
    return name


def _base_scenario(base: dict, inline: dict, source: str, directory: Path | None) -> Scenario:
    """The study's base scenario: named in `base.scenario`, or written inline."""
    if "scenario" in base and inline:
        first = next(iter(inline))
        raise InputError(
            first, "the base scenario is named in base.scenario; do not also write it inline"
        )
    if "scenario" in base:
        ref = checks.text(base["scenario"], "base.scenario")
        target: str | Path = ref
        if is_path(ref):
            path = Path(ref)
            if not path.is_absolute() and directory is not None:
                path = Path(directory) / path
            target = path
        try:
            return load_scenario(target)
        except InputError as exc:
            raise InputError("base.scenario", str(exc)) from None
    if inline:
        return scenario_from_dict(inline, source)
    raise InputError("base.scenario", "missing: name a scenario here or write its tables inline")


def _mpc_changes(value: Any, field: str) -> dict[str, Any]:
    """A table of `MPCSettings` changes; its values are checked by `Scenario.with_mpc`."""
    changes = checks.table(value, field)
    checks.keys(changes, field, (*_MPC_FIELDS, "weights"))
    if "weights" in changes:
        weights = checks.table(changes["weights"], f"{field}.weights")
        checks.keys(weights, f"{field}.weights", _WEIGHT_FIELDS)
        changes["weights"] = weights
    for key, raw in changes.items():
        if isinstance(raw, list):  # the settings keep sequences as tuples
            changes[key] = tuple(raw)
    return changes


def _spec_from_dict(data: dict, source: str, text: str, directory: Path | None) -> SweepSpec:
    checks.keys(data, None, _TOP_KEYS)
    if "study" not in data:
        raise InputError("study", "missing required table [study]")
    study = checks.table(data["study"], "study")
    checks.keys(study, "study", _STUDY_KEYS, ("name",))
    name = _study_name(study["name"], "study.name")
    description = checks.text(study.get("description", ""), "study.description", allow_empty=True)
    seeds = checks.integer(study.get("seeds", 1), "study.seeds", "seeds")
    base_seed = checks.integer(study.get("base_seed", 0), "study.base_seed", "seed")
    fmt = checks.choice(study.get("format", "parquet"), "study.format", FORMATS)

    base = checks.table(data.get("base", {}), "base")
    checks.keys(base, "base", _BASE_KEYS)
    inline = {k: data[k] for k in _SCENARIO_TABLES if k in data}
    scenario = _base_scenario(base, inline, source, directory)
    if "duration" in base:
        duration = checks.number(base["duration"], "base.duration", "duration", positive=True)
        with within("base.duration"):
            scenario = _reason_only(lambda: scenario.replace(duration=duration))
    controller = checks.choice(base.get("controller", "vompc"), "base.controller", CONTROLLER_KINDS)
    mpc_path = "mpc"
    if "mpc" in base:
        changes = _mpc_changes(base["mpc"], "base.mpc")
        try:
            scenario = scenario.with_mpc(**changes)
        except InputError as exc:  # named where the study wrote it, not in the base scenario
            raise InputError(f"base.{exc.field}" if exc.field else "base.mpc", exc.reason) from None
        mpc_path = "base.mpc"

    encounters = None
    if "encounters" in data:
        table = checks.table(data["encounters"], "encounters")
        with within("encounters"):
            encounters = EncounterSpec.from_table(table)
    if seeds > 1 and encounters is None:
        raise InputError(
            "study.seeds",
            f"must be 1 without an [encounters] table (every run is deterministic), got {seeds}",
        )

    grid = _parse_grid(data.get("grid", {}), scenario, encounters)
    variants: dict[str, dict[str, Any]] = {}
    if "variants" in data:
        variants = _parse_variants(data["variants"], scenario, encounters, grid)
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
        raise InputError("grid", f"describes {spec.n_runs} runs, more than {MAX_RUNS}")
    return spec


def _grid_values(raw: Any, path: str) -> list[Any]:
    if not isinstance(raw, list):
        raise InputError(path, f"must be an array of values, got {checks.describe(raw)}")
    if not raw:
        raise InputError(path, "must list at least one value")
    for k, value in enumerate(raw):
        for j in range(k):
            if raw[j] == value and type(raw[j]) is type(value):
                raise InputError(f"{path}[{k}]", f"repeats {path}[{j}]")
    return raw


def _weight_axes(value: Any, path: str, base: Scenario) -> list[GridAxis]:
    sub = checks.table(value, path)
    checks.keys(sub, path, _WEIGHT_FIELDS)
    axes = []
    for key, raw in sub.items():
        vals = []
        for k, v in enumerate(_grid_values(raw, f"{path}.{key}")):
            with within(f"{path}.{key}[{k}]"):
                checked = _reason_only(lambda k=key, v=v: base.with_mpc(weights={k: v})).mpc.weights
            vals.append(getattr(checked, key))
        axes.append(GridAxis(f"weights.{key}", tuple(vals)))
    return axes


def _encounter_axes(value: Any, path: str, encounters: EncounterSpec | None) -> list[GridAxis]:
    if encounters is None:
        raise InputError(path, "varies the encounters, but the study has no [encounters] table")
    sub = checks.table(value, path)
    checks.keys(sub, path, ENCOUNTER_KEYS)
    axes = []
    for key, raw in sub.items():
        vals = []
        for k, v in enumerate(_grid_values(raw, f"{path}.{key}")):
            try:
                changed = encounters.with_changes(**{key: v})
            except InputError as exc:  # `speed[1]` of the value is `grid.encounters.speed[0][1]`
                where, field = f"{path}.{key}[{k}]", exc.field or ""
                if field == key or field.startswith(f"{key}["):
                    raise InputError(where + field[len(key) :], exc.reason) from None
                raise InputError(where, f"{field}: {exc.reason}" if field else exc.reason) from None
            vals.append(getattr(changed, key))
        axes.append(GridAxis(f"encounters.{key}", tuple(vals)))
    return axes


def _parse_grid(raw: Any, base: Scenario, encounters: EncounterSpec | None) -> tuple[GridAxis, ...]:
    table = checks.table(raw, "grid")
    allowed = ("controller", "duration", *_MPC_FIELDS, "weights", "encounters")
    checks.keys(table, "grid", allowed)
    axes: list[GridAxis] = []
    for key, value in table.items():
        path = f"grid.{key}"
        if key == "weights":
            axes += _weight_axes(value, path, base)
        elif key == "encounters":
            axes += _encounter_axes(value, path, encounters)
        elif key == "controller":
            vals = _grid_values(value, path)
            for k, v in enumerate(vals):
                checks.choice(v, f"{path}[{k}]", CONTROLLER_KINDS)
            axes.append(GridAxis(key, tuple(vals)))
        elif key == "duration":
            vals = []
            for k, v in enumerate(_grid_values(value, path)):
                with within(f"{path}[{k}]"):
                    vals.append(checks.number(v, None, "duration", positive=True))
                    _reason_only(lambda d=vals[-1]: base.replace(duration=d))
            axes.append(GridAxis(key, tuple(vals)))
        else:
            vals = []
            for k, v in enumerate(_grid_values(value, path)):
                v = tuple(v) if isinstance(v, list) else v
                with within(f"{path}[{k}]"):
                    checked = _reason_only(lambda k=key, v=v: base.with_mpc(**{k: v})).mpc
                got = getattr(checked, key)
                vals.append(list(got) if isinstance(got, tuple) else got)
            axes.append(GridAxis(key, tuple(vals)))
    return tuple(axes)


def _reason_only(build: Any) -> Any:
    """Call `build`; an `InputError` keeps its reason only.

    The caller re-roots it where the value was written (a grid value, not the base
    scenario's field it sets).
    """
    try:
        return build()
    except InputError as exc:
        raise InputError(None, exc.reason) from None


def _parse_variants(
    raw: Any,
    base: Scenario,
    encounters: EncounterSpec | None,
    grid: tuple[GridAxis, ...],
) -> dict[str, dict[str, Any]]:
    """`[variants.NAME]` tables: each holds grid keys with one value apiece (not arrays).

    A variant is read as a one-point grid (`_parse_grid`), so its values are checked as
    the grid's are; a key may not also be a grid axis, where the two would disagree.
    """
    table = checks.table(raw, "variants")
    if not table:
        raise InputError("variants", "must name at least one variant")
    axes = {a.key for a in grid}
    out: dict[str, dict[str, Any]] = {}
    for name, body in table.items():
        path = f"variants.{name}"
        if not _NAME_RE.fullmatch(name) or len(name) > MAX_NAME_LENGTH:
            raise InputError(
                path,
                f"a variant's name must be letters, digits, '-' or '_' (at most {MAX_NAME_LENGTH})",
            )
        body = checks.table(body, path)
        as_grid: dict[str, Any] = {}  # a one-point grid: a value list, or a table of them
        for key, value in body.items():
            if isinstance(value, dict):
                as_grid[key] = {k: [v] for k, v in value.items()}
            else:
                as_grid[key] = [value]
        try:
            parsed = _parse_grid(as_grid, base, encounters)
        except InputError as exc:  # re-rooted: the one-point grid's path is the variant's
            where = (exc.field or "grid").replace("[0]", "")
            where = path + where[len("grid") :] if where.startswith("grid") else where
            raise InputError(where, exc.reason, exc.source) from None
        values = {a.key: a.values[0] for a in parsed}
        for key in values:
            if key in axes:
                raise InputError(
                    f"{path}.{key}", f"is also a grid axis (grid.{key}); set it in one place"
                )
        out[name] = values
    return out
