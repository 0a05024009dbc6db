r"""The records of a scenario: robots, obstacles, the model to build, and the whole `Scenario`.

Each record checks its own fields on construction with `vompc_edu.checks` and raises
`InputError` naming the field (``radius: must be positive, got -0.1``); the reader
(`vompc_edu.scenario.reader`) re-roots those fields under the entry they came from
(``robots[1].radius``). `Scenario` checks what involves more than one record (unique names,
neighbours that exist, a control period within the duration) and names the file it came from.

Obstacles are the paper's non-cooperative discs moving at constant velocity,
$p_{obs}(t) = p_{obs}(0) + v_{obs} t$ (section III-B). Each robot has a body `radius` and a
larger `safety_radius`, the paper's $r_{rob}$: the velocity obstacle of eq. (11) uses the
disc $D(p_B - p_A, r_{rob} + r_{obs})$.
"""

from __future__ import annotations

import copy
import functools
import math
import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from dataclasses import replace as _dc_replace
from typing import Any

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, MAX_NAME_LENGTH, MAX_TEXT_LENGTH, InputError, within
from vompc_edu.formation import Formation, LeaderPath, ValueEqual
from vompc_edu.models import RobotModel, make_model
from vompc_edu.settings import CostWeights, MPCSettings

from .resources import toml_dumps

__all__ = ["ModelSpec", "ObstacleSpec", "RobotSpec", "Scenario", "ScenarioError"]

ScenarioError = InputError
"""A malformed scenario: the package's one input error, ``"{source}: {field}: {reason}"``."""


def _name(value: Any, field_name: str) -> str:
    return checks.text(value, field_name, max_length=MAX_NAME_LENGTH, printable=True)


def _check_params(value: Any, name: str, depth: int = 0) -> None:
    """Model parameters: plain TOML values, every number finite."""
    if depth > 20:
        raise InputError(name, "is nested too deeply")
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise InputError(name, f"keys must be strings, got {key!r}")
            _check_params(item, checks.field_path(name, key), depth + 1)
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            _check_params(item, f"{name}[{k}]", depth + 1)
    elif isinstance(value, float) and not math.isfinite(value):
        raise InputError(name, f"must be finite, got {checks.describe(value)}")


def _tolist(array: np.ndarray) -> list[float]:
    return [float(x) for x in array]


# ---------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True, eq=False, kw_only=True)
class RobotSpec(ValueEqual):
    r"""One robot of the formation.

    Parameters
    ----------
    name
        Unique name (``"asr1"``), used by other robots' `neighbours`.
    position
        Initial position $p_i(0)$ [m], world frame, shape (2,).
    heading
        Initial heading $\psi_i(0)$ [rad] (ignored by models without one).
    velocity
        Initial velocity [m/s] in the world frame, shape (2,).
    radius
        Body radius [m], for collision counting.
    safety_radius
        Safe radius $r_{rob} \ge$ `radius` [m] used in the velocity obstacle (eq. 11).
    offset
        Formation slot $d_i$ [m] relative to the virtual leader: the goal is
        $p_i \to p_r + d_i$.
    neighbours
        Names of the robots whose predicted trajectories this robot receives ($a_{ij} = 1$).
    """

    name: str
    position: np.ndarray
    heading: float = 0.0
    velocity: np.ndarray = (0.0, 0.0)  # type: ignore[assignment]
    radius: float
    safety_radius: float
    offset: np.ndarray
    neighbours: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("name", _name(self.name, "name"))
        set_("position", checks.vector(self.position, "position", "coordinate"))
        set_("heading", checks.number(self.heading, "heading", "angle"))
        set_("velocity", checks.vector(self.velocity, "velocity", "velocity"))
        radius = checks.number(self.radius, "radius", "length", positive=True)
        safety = checks.number(self.safety_radius, "safety_radius", "length", positive=True)
        if safety < radius:
            raise InputError(
                "safety_radius", f"must be at least radius ({radius!r} m), got {safety!r}"
            )
        set_("radius", radius)
        set_("safety_radius", safety)
        set_("offset", checks.vector(self.offset, "offset", "coordinate"))
        neighbours = self.neighbours
        if isinstance(neighbours, (str, bytes, Mapping)) or not isinstance(neighbours, Iterable):
            raise InputError(
                "neighbours", f"must be an array of strings, got {checks.describe(neighbours)}"
            )
        names = tuple(neighbours)
        for k, other in enumerate(names):
            _name(other, f"neighbours[{k}]")
            if other in names[:k]:
                raise InputError("neighbours", f"lists {other!r} twice")
        set_("neighbours", names)

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> RobotSpec:
        """Read a ``[[robots]]`` table: its keys checked, then its values by the constructor."""
        checks.keys(table, None, _ROBOT_KEYS, _ROBOT_REQUIRED)
        return cls(**table)

    def to_dict(self) -> dict[str, Any]:
        """Return the ``[[robots]]`` table of a scenario file."""
        return {
            "name": self.name,
            "position": _tolist(self.position),
            "heading": self.heading,
            "velocity": _tolist(self.velocity),
            "radius": self.radius,
            "safety_radius": self.safety_radius,
            "offset": _tolist(self.offset),
            "neighbours": list(self.neighbours),
        }


@dataclass(frozen=True, eq=False, kw_only=True)
class ObstacleSpec(ValueEqual):
    r"""A non-cooperative disc moving at constant velocity: $p(t) = p(0) + v t$.

    Parameters
    ----------
    name
        Unique name among the obstacles.
    position
        $p(0)$ [m], shape (2,).
    velocity
        $v$ [m/s], shape (2,); zero for a static obstacle.
    radius
        $r_{obs} > 0$ [m].
    """

    name: str
    position: np.ndarray
    velocity: np.ndarray = (0.0, 0.0)  # type: ignore[assignment]
    radius: float

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("name", _name(self.name, "name"))
        set_("position", checks.vector(self.position, "position", "coordinate"))
        set_("velocity", checks.vector(self.velocity, "velocity", "velocity"))
        set_("radius", checks.number(self.radius, "radius", "length", positive=True))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], index: int) -> ObstacleSpec:
        """Read an ``[[obstacles]]`` table; an unnamed obstacle is ``obstacle{index + 1}``."""
        checks.keys(table, None, _OBSTACLE_KEYS, _OBSTACLE_REQUIRED)
        return cls(**{"name": f"obstacle{index + 1}", **table})

    def position_at(self, t: Any) -> np.ndarray:
        """Position $p(t)$ [m] at times `t` [s]: shape ``t.shape + (2,)``."""
        times = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(times)):
            raise InputError("t", "must be finite")
        return self.position + times[..., None] * self.velocity

    def to_dict(self) -> dict[str, Any]:
        """Return the ``[[obstacles]]`` table of a scenario file."""
        return {
            "name": self.name,
            "position": _tolist(self.position),
            "velocity": _tolist(self.velocity),
            "radius": self.radius,
        }


@dataclass(frozen=True, eq=False)
class ModelSpec(ValueEqual):
    """Which robot model to build: `vompc_edu.models.make_model(name, **params)`.

    Parameters
    ----------
    name
        Model name (``"asr"``, ``"double_integrator"``).
    params
        Keyword parameters of the model (a read-only copy is kept).
    """

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _name(self.name, "name")
        checks.table(self.params, "params")
        _check_params(self.params, "params")
        frozen = types.MappingProxyType(copy.deepcopy(dict(self.params)))
        object.__setattr__(self, "params", frozen)

    def __reduce__(self) -> tuple[Any, ...]:
        # a mappingproxy cannot be pickled; rebuild from a plain dict
        return (type(self), (self.name, copy.deepcopy(dict(self.params))))

    def to_dict(self) -> dict[str, Any]:
        """Return the ``[model]`` table of a scenario file (``params`` omitted when empty)."""
        data: dict[str, Any] = {"name": self.name}
        if self.params:
            data["params"] = copy.deepcopy(dict(self.params))
        return data


@dataclass(frozen=True, eq=False, kw_only=True)
class Scenario(ValueEqual):
    """A complete scenario: what to simulate, for how long, with which controller settings.

    Construction checks everything that involves more than one field (unique names,
    neighbours that exist, magnitude limits) and raises `ScenarioError` with the field path.
    Equality ignores `source`.

    Parameters
    ----------
    name
        Scenario name (packaged scenarios: the file's stem).
    description
        One line for humans.
    duration
        Simulated time [s].
    model
        Robot model to build (`build_model`).
    mpc
        Controller settings shared by all robots.
    leader
        Virtual leader path $p_r(t)$.
    robots
        The formation members; their `offset`s and `neighbours` give `formation`.
    obstacles
        Constant-velocity discs.
    source
        Where the scenario came from, used in error messages.
    """

    name: str
    description: str = ""
    duration: float
    model: ModelSpec
    mpc: MPCSettings = field(default_factory=MPCSettings)
    leader: LeaderPath
    robots: tuple[RobotSpec, ...]
    obstacles: tuple[ObstacleSpec, ...] = ()
    source: str = field(default="<scenario>", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.source, str) or not self.source:
            object.__setattr__(self, "source", "<scenario>")

        def fail(path: str | None, reason: str) -> None:
            raise InputError(path, reason, self.source)

        with within("scenario", self.source):
            _name(self.name, "name")
            checks.text(
                self.description,
                "description",
                allow_empty=True,
                max_length=MAX_TEXT_LENGTH,
                printable=True,
            )
            duration = checks.number(self.duration, "duration", "duration", positive=True)
        object.__setattr__(self, "duration", duration)

        if not isinstance(self.model, ModelSpec):
            fail("model", f"must be a ModelSpec, got {type(self.model).__name__}")
        if not isinstance(self.mpc, MPCSettings):
            fail("mpc", f"must be MPCSettings, got {type(self.mpc).__name__}")
        if self.mpc.dt > self.duration:
            fail(
                "mpc.dt",
                f"must not exceed scenario.duration ({self.duration!r} s), got {self.mpc.dt!r}",
            )
        if not isinstance(self.leader, LeaderPath):
            fail("leader", f"must be a LeaderPath, got {type(self.leader).__name__}")
        times = np.array([0.0, self.duration])
        with np.errstate(all="ignore"):
            position = np.asarray(self.leader.position(times), dtype=float)
            velocity = np.asarray(self.leader.velocity(times), dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            fail("leader", "the path's position or velocity is not finite within the duration")

        robots = self._records("robots", self.robots, RobotSpec, BOUNDS["robots"].high)
        if not robots:
            fail("robots", "must list at least one robot")
        first: dict[str, int] = {}
        for k, robot in enumerate(robots):
            first.setdefault(robot.name, k)
        for k, robot in enumerate(robots):
            if first[robot.name] != k:
                fail(
                    f"robots[{k}].name",
                    f"duplicate robot name {robot.name!r} (also robots[{first[robot.name]}])",
                )
        for k, robot in enumerate(robots):
            for other in robot.neighbours:
                if other == robot.name:
                    fail(f"robots[{k}].neighbours", f"names the robot itself ({other!r})")
                if other not in first:
                    hint = checks.closest(other, first)
                    more = f"; did you mean {hint!r}?" if hint else ""
                    fail(
                        f"robots[{k}].neighbours",
                        f"unknown robot {other!r} (known: {checks.listing(first)}){more}",
                    )
        object.__setattr__(self, "robots", robots)

        obstacles = self._records(
            "obstacles", self.obstacles, ObstacleSpec, BOUNDS["obstacles"].high
        )
        seen: dict[str, int] = {}
        for k, obstacle in enumerate(obstacles):
            seen.setdefault(obstacle.name, k)
        for k, obstacle in enumerate(obstacles):
            if seen[obstacle.name] != k:
                fail(
                    f"obstacles[{k}].name",
                    f"duplicate obstacle name {obstacle.name!r} "
                    f"(also obstacles[{seen[obstacle.name]}])",
                )
        object.__setattr__(self, "obstacles", obstacles)

    def _records(self, name: str, value: Any, kind: type, most: float) -> tuple[Any, ...]:
        """`value` as a tuple of at most `most` records of type `kind`."""
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
            raise InputError(name, f"must be a sequence of {kind.__name__}", self.source)
        items = tuple(value)
        if len(items) > most:
            raise InputError(
                name, f"must list at most {most:g} {name}, got {len(items)}", self.source
            )
        for k, item in enumerate(items):
            if not isinstance(item, kind):
                raise InputError(
                    f"{name}[{k}]",
                    f"must be a {kind.__name__}, got {type(item).__name__}",
                    self.source,
                )
        return items

    # -- derived views ----------------------------------------------------------------------

    @property
    def robot_names(self) -> tuple[str, ...]:
        """Robot names in file order (the robot indices of `formation`)."""
        return tuple(r.name for r in self.robots)

    @functools.cached_property
    def formation(self) -> Formation:
        """Formation graph and offsets built from the robots' `neighbours` and `offset`s."""
        index = {name: k for k, name in enumerate(self.robot_names)}
        lists = [[index[other] for other in robot.neighbours] for robot in self.robots]
        return Formation.from_neighbour_lists(lists, [r.offset for r in self.robots])

    def robot_index(self, name: str) -> int:
        """Return the index of robot `name`; `InputError` listing the known names otherwise."""
        for k, robot in enumerate(self.robots):
            if robot.name == name:
                return k
        raise InputError(
            "name", f"unknown robot {name!r} (known: {checks.listing(self.robot_names)})"
        )

    def slot_positions(self, t: Any) -> np.ndarray:
        """Return the slots $p_r(t) + d_i$ [m] at times `t` [s]: shape ``t.shape + (n, 2)``."""
        return self.formation.slot_positions(self.leader.position(t))

    def obstacle_positions(self, t: Any) -> np.ndarray:
        """Return the obstacle centres [m] at times `t` [s]: shape ``t.shape + (m, 2)``."""
        times = np.asarray(t, dtype=float)
        if not self.obstacles:
            return np.zeros((*times.shape, 0, 2))
        return np.stack([o.position_at(times) for o in self.obstacles], axis=-2)

    def build_model(self) -> RobotModel:
        """Build the robot model: `vompc_edu.models.make_model(model.name, **model.params)`."""
        return make_model(self.model.name, **self.model.params)

    def initial_states(self, model: RobotModel | None = None) -> np.ndarray:
        """Stack `model.make_state(position, velocity, heading)`: shape ``(n, model.nx)``.

        The model is built with `build_model` when not given.
        """
        if model is None:
            model = self.build_model()
        states = [
            np.asarray(model.make_state(r.position, r.velocity, r.heading), dtype=float)
            for r in self.robots
        ]
        return np.stack(states)

    # -- editing -----------------------------------------------------------------------------

    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with fields replaced, validated again (ScenarioError if invalid)."""
        return _dc_replace(self, **changes)

    def with_obstacles(self, obstacles: Iterable[ObstacleSpec | Mapping[str, Any]]) -> Scenario:
        """Return a copy with these obstacles; mappings are read like ``[[obstacles]]`` tables."""
        if isinstance(obstacles, (str, bytes, Mapping)) or not isinstance(obstacles, Iterable):
            raise InputError("obstacles", "must be a sequence of obstacles", self.source)
        items = []
        for k, item in enumerate(obstacles):
            if isinstance(item, Mapping):
                with within(f"obstacles[{k}]", self.source):
                    item = ObstacleSpec.from_table(item, k)
            items.append(item)
        return self.replace(obstacles=tuple(items))

    def with_mpc(self, **changes: Any) -> Scenario:
        """Return a copy with some `MPCSettings` fields changed (``weights`` may be a mapping)."""
        known = {f.name for f in fields(MPCSettings)}
        for name in changes:
            if name not in known:
                hint = checks.closest(name, known)
                more = f", did you mean {hint!r}?" if hint else ""
                raise InputError(f"mpc.{name}", f"unknown setting{more}", self.source)
        weights = changes.get("weights")
        if isinstance(weights, Mapping):
            for name in weights:
                if name not in {f.name for f in fields(CostWeights)}:
                    raise InputError(f"mpc.weights.{name}", "unknown weight", self.source)
            changes["weights"] = dict(weights)
        with within("mpc", self.source):
            mpc = self.mpc.with_changes(**changes)
        return self.replace(mpc=mpc)

    # -- export ------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Return the nested mapping of the TOML file (`scenario_from_dict` reads it back)."""
        data: dict[str, Any] = {
            "scenario": {
                "name": self.name,
                "description": self.description,
                "duration": self.duration,
            },
            "model": self.model.to_dict(),
            "mpc": self.mpc.to_dict(),
            "leader": self.leader.to_dict(),
            "robots": [r.to_dict() for r in self.robots],
        }
        if self.obstacles:
            data["obstacles"] = [o.to_dict() for o in self.obstacles]
        return data

    def to_toml(self) -> str:
        """Return the scenario as TOML text; `scenario_from_toml` reads it back equal."""
        header = (
            f"# vompc-edu scenario {self.name!r}, exported with every setting written out.\n"
            "# Format: docs/scenario-format.md\n\n"
        )
        return header + toml_dumps(self.to_dict())


_ROBOT_KEYS = tuple(f.name for f in fields(RobotSpec))
_ROBOT_REQUIRED = ("name", "position", "radius", "safety_radius", "offset")
_OBSTACLE_KEYS = tuple(f.name for f in fields(ObstacleSpec))
_OBSTACLE_REQUIRED = ("position", "radius")
