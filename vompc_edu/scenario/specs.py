r"""Scenarios: robots, obstacles, virtual leader and controller settings, read from TOML.

A scenario file (format: `docs/scenario-format.md`) is read with the standard library's
`tomllib`, checked field by field and turned into frozen dataclasses: `Scenario` holding a
`ModelSpec`, the `MPCSettings`, a `LeaderPath`, `RobotSpec`s and `ObstacleSpec`s.
`Scenario.to_toml()` writes it back (with `tomli_w`), and
`scenario_from_toml(s.to_toml()) == s`.

Every malformed input raises `ScenarioError`, a `ValueError` whose message is one line
`"{source}: {field}: {what is wrong}"`, for example
`paper.toml: robots[1].radius: must be positive, got -0.1`.

Obstacles are the paper's non-cooperative discs moving at constant velocity,
$p_{obs}(t) = p_{obs}(0) + v_{obs} t$ (section III-B). Each robot has a body `radius` and a
larger `safety_radius`, the paper's $r_{rob}$: the velocity obstacle of eq. (11) uses the
disc $D(p_B - p_A, r_{rob} + r_{obs})$.
"""

from __future__ import annotations

import copy
import datetime
import difflib
import functools
import importlib
import math
import os
import re
import tomllib
import types
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from dataclasses import replace as _dc_replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ..formation import LEADER_KINDS, Formation, LeaderPath, _ValueEqual, make_leader
from ..settings import MAX_HALFPLANE_SLOTS, MAX_HORIZON, MAX_ITERATIONS, CostWeights, MPCSettings

__all__ = [
    "MAX_COORDINATE",
    "MAX_DURATION",
    "MAX_FILE_BYTES",
    "MAX_HORIZON",
    "MAX_OBSTACLES",
    "MAX_ROBOTS",
    "MAX_SPEED",
    "MIN_LENGTH",
    "ModelSpec",
    "ObstacleSpec",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "field_path",
    "list_scenarios",
    "load_scenario",
    "packaged_scenario_path",
    "parse_toml_text",
    "read_toml_file",
    "scenario_from_dict",
    "scenario_from_toml",
]

MAX_COORDINATE = 1e6
"""Largest accepted magnitude of a position, offset, radius or other length [m]."""
MIN_LENGTH = 1e-12
"""Smallest accepted radius, circle radius or wavelength [m]: the smallest radius the
velocity-obstacle geometry accepts (`vompc_edu.geometry.MIN_SCALE`), far from the underflow
of its square and the overflow of the rates it divides."""
MAX_SPEED = 1e3
"""Largest accepted speed of a robot, obstacle or leader component [m/s]."""
MAX_ANGLE = 1e6
"""Largest accepted magnitude of an angle [rad]."""
MAX_DURATION = 1e5
"""Largest accepted duration, control period, VO horizon or time limit [s]."""
MAX_WEIGHT = 1e12
"""Largest accepted cost weight."""
MAX_ROBOTS = 1000
"""Largest accepted number of robots."""
MAX_OBSTACLES = 10_000
"""Largest accepted number of obstacles."""
MAX_WAYPOINTS = 10_000
"""Largest accepted number of leader waypoints."""
MAX_NAME_LENGTH = 100
"""Longest accepted robot, obstacle, model or scenario name (characters)."""
MAX_DESCRIPTION_LENGTH = 500
"""Longest accepted description (characters)."""
MAX_FILE_BYTES = 1_000_000
"""Largest accepted scenario file [bytes]."""

_SCENARIO_PACKAGE = "vompc_edu"
_SCENARIO_DIR = "scenarios"
_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")


# ---------------------------------------------------------------------------------------------
# errors


class ScenarioError(ValueError):
    """A malformed scenario: one line ``"{source}: {field}: {what is wrong}"``.

    Parameters
    ----------
    source
        Where the scenario came from (a file name, ``"<upload>"``), or ``None``.
    field
        Path of the offending entry (``robots[1].radius``, ``mpc.weights.slack``), or
        ``None`` when the problem concerns the whole input (invalid TOML, missing file).
    reason
        What is wrong, in a few words, with the offending value where there is one.
    """

    def __init__(self, source: str | None, field: str | None, reason: str) -> None:
        self.source = _one_line(source) if source else None
        self.field = _one_line(field) if field else None
        self.reason = _one_line(reason)
        parts = [p for p in (self.source, self.field) if p]
        super().__init__(": ".join([*parts, self.reason]))

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.source, self.field, self.reason))


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _describe(value: Any) -> str:
    """Render a user-supplied value for a message, in TOML spelling, short and on one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        if abs(value) < 10**15:
            return str(value)
        try:
            return f"{float(value):.3g}"
        except OverflowError:
            return "an integer too large to represent"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"string {text!r}"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (datetime.date, datetime.time)):
        return f"a date/time {value.isoformat()}"
    return f"a {type(value).__name__}"


def field_path(path: str, key: str) -> str:
    """`path.key` for an error message, the key quoted when it is not a plain name.

    An empty, blank or control-character key is then still visible in the message.
    """
    name = key if _NAME_RE.fullmatch(key) else repr(key)
    return f"{path}.{name}" if path else name


_FIELD_RE = re.compile(r"([A-Za-z_]\w*(?:\[\d+\])?(?:\.[A-Za-z_]\w*(?:\[\d+\])?)*)\s+(.+)", re.S)


def _split_field(message: str, known: Iterable[str]) -> tuple[str | None, str]:
    """Split ``"radius must be positive"`` into ``("radius", "must be positive")``.

    Only when the first word names one of `known` (before any ``.`` or ``[``); otherwise the
    field is ``None`` and the message is kept whole.
    """
    match = _FIELD_RE.fullmatch(message.strip())
    if match:
        head = re.split(r"[.\[]", match.group(1), maxsplit=1)[0]
        if head in set(known):
            return match.group(1), match.group(2)
    return None, message


def _error_text(exc: BaseException) -> str:
    text = _one_line(exc)
    return text or type(exc).__name__


def _closest(word: str, options: Iterable[str]) -> str | None:
    found = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return found[0] if found else None


def _listing(names: Sequence[str], limit: int = 12) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


# ---------------------------------------------------------------------------------------------
# value checks shared by the dataclasses (ValueError naming the argument)


def _check_name(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a string, got {_describe(value)}")
    if not value:
        raise ValueError(f"{name} must not be empty")
    if len(value) > MAX_NAME_LENGTH:
        raise ValueError(f"{name} must be at most {MAX_NAME_LENGTH} characters, got {len(value)}")
    if not value.isprintable():
        raise ValueError(f"{name} must hold printable characters only, got {value!r}")
    return value


def _check_number(
    value: Any,
    name: str,
    *,
    limit: float,
    unit: str,
    positive: bool = False,
    nonnegative: bool = False,
) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name} must be a number, got {_describe(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ValueError(f"{name} must be finite, got {_describe(value)}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {_describe(number)}")
    if positive and number <= 0:
        raise ValueError(f"{name} must be positive, got {number!r}")
    if nonnegative and number < 0:
        raise ValueError(f"{name} must be non-negative, got {number!r}")
    if abs(number) > limit:
        raise ValueError(f"{name} must lie within ±{limit:.0e} {unit}, got {number!r}")
    return number


def _check_min_length(value: float, name: str) -> float:
    """Radii and the lengths a leader path divides by: at least `MIN_LENGTH`."""
    if value < MIN_LENGTH:
        raise ValueError(f"{name} must be at least {MIN_LENGTH:g} m, got {value!r}")
    return value


def _check_vector(value: Any, name: str, *, limit: float, unit: str) -> np.ndarray:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ValueError(f"{name} must be a pair of numbers, got {_describe(value)}")
    if len(value) != 2:
        raise ValueError(f"{name} must be a pair of numbers, got {len(value)} items")
    parts = [_check_number(v, f"{name}[{k}]", limit=limit, unit=unit) for k, v in enumerate(value)]
    array = np.array(parts, dtype=float)
    array.setflags(write=False)
    return array


def _check_params(value: Any, name: str, depth: int = 0) -> None:
    """Model parameters: plain TOML values, every number finite."""
    if depth > 20:
        raise ValueError(f"{name} is nested too deeply")
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{name} keys must be strings, got {key!r}")
            _check_params(item, field_path(name, key), depth + 1)
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            _check_params(item, f"{name}[{k}]", depth + 1)
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {_describe(value)}")


def _tolist(array: np.ndarray) -> list[float]:
    return [float(x) for x in array]


# ---------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True, eq=False, kw_only=True)
class RobotSpec(_ValueEqual):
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
        set_("name", _check_name(self.name, "name"))
        set_("position", _check_vector(self.position, "position", limit=MAX_COORDINATE, unit="m"))
        set_("heading", _check_number(self.heading, "heading", limit=MAX_ANGLE, unit="rad"))
        set_("velocity", _check_vector(self.velocity, "velocity", limit=MAX_SPEED, unit="m/s"))
        radius = _check_number(self.radius, "radius", limit=MAX_COORDINATE, unit="m", positive=True)
        safety = _check_number(
            self.safety_radius, "safety_radius", limit=MAX_COORDINATE, unit="m", positive=True
        )
        _check_min_length(radius, "radius")
        if safety < radius:
            raise ValueError(
                f"safety_radius must be at least radius ({radius!r} m), got {safety!r}"
            )
        set_("radius", radius)
        set_("safety_radius", safety)
        set_("offset", _check_vector(self.offset, "offset", limit=MAX_COORDINATE, unit="m"))
        neighbours = self.neighbours
        if isinstance(neighbours, (str, bytes)) or not isinstance(neighbours, Iterable):
            raise ValueError(f"neighbours must be a list of robot names, got {neighbours!r}")
        names = tuple(neighbours)
        for k, other in enumerate(names):
            _check_name(other, f"neighbours[{k}]")
            if other in names[:k]:
                raise ValueError(f"neighbours lists {other!r} twice")
        set_("neighbours", names)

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
class ObstacleSpec(_ValueEqual):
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
        set_("name", _check_name(self.name, "name"))
        set_("position", _check_vector(self.position, "position", limit=MAX_COORDINATE, unit="m"))
        set_("velocity", _check_vector(self.velocity, "velocity", limit=MAX_SPEED, unit="m/s"))
        radius = _check_number(self.radius, "radius", limit=MAX_COORDINATE, unit="m", positive=True)
        set_("radius", _check_min_length(radius, "radius"))

    def position_at(self, t: Any) -> np.ndarray:
        """Position $p(t)$ [m] at times `t` [s]: shape ``t.shape + (2,)``."""
        times = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(times)):
            raise ValueError("t must be finite")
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
class ModelSpec(_ValueEqual):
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
        _check_name(self.name, "name")
        if not isinstance(self.params, Mapping):
            raise ValueError(f"params must be a table, got {_describe(self.params)}")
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


# limits on MPCSettings fields that settings.py itself does not bound
_MPC_LIMITS: dict[str, tuple[float, str]] = {
    "horizon": (MAX_HORIZON, ""),
    "max_iterations": (MAX_ITERATIONS, ""),
    "substeps": (MAX_ITERATIONS, ""),
    "halfplane_slots": (MAX_HALFPLANE_SLOTS, ""),
    "dt": (MAX_DURATION, " s"),
    "tau": (MAX_DURATION, " s"),
    "time_limit": (MAX_DURATION, " s"),
    "iteration_tol": (1e6, " N"),
}

# value category of every leader parameter, by name, for the magnitude limits
_LEADER_LIMITS: dict[str, tuple[float, str]] = {
    "start": (MAX_COORDINATE, "m"),
    "center": (MAX_COORDINATE, "m"),
    "points": (MAX_COORDINATE, "m"),
    "radius": (MAX_COORDINATE, "m"),
    "amplitude": (MAX_COORDINATE, "m"),
    "wavelength": (MAX_COORDINATE, "m"),
    "velocity": (MAX_SPEED, "m/s"),
    "speed": (MAX_SPEED, "m/s"),
    "phase": (MAX_ANGLE, "rad"),
}


@dataclass(frozen=True, eq=False, kw_only=True)
class Scenario(_ValueEqual):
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
            raise ScenarioError(self.source, path, reason)

        def check(path: str, func: Callable[[], Any], argument: str) -> Any:
            try:
                return func()
            except ValueError as exc:
                sub, reason = _split_field(str(exc), (argument,))
                fail(path if sub == argument else path + (f".{sub}" if sub else ""), reason)

        check("scenario.name", lambda: _check_name(self.name, "name"), "name")
        if not isinstance(self.description, str):
            fail("scenario.description", f"must be a string, got {_describe(self.description)}")
        if len(self.description) > MAX_DESCRIPTION_LENGTH:
            fail(
                "scenario.description",
                f"must be at most {MAX_DESCRIPTION_LENGTH} characters, got {len(self.description)}",
            )
        if self.description and not self.description.isprintable():
            fail("scenario.description", "must be one line of printable characters")
        duration = check(
            "scenario.duration",
            lambda: _check_number(
                self.duration, "duration", limit=MAX_DURATION, unit="s", positive=True
            ),
            "duration",
        )
        object.__setattr__(self, "duration", duration)

        if not isinstance(self.model, ModelSpec):
            fail("model", f"must be a ModelSpec, got {type(self.model).__name__}")
        if not isinstance(self.mpc, MPCSettings):
            fail("mpc", f"must be MPCSettings, got {type(self.mpc).__name__}")
        self._check_mpc_limits(fail)
        if not isinstance(self.leader, LeaderPath):
            fail("leader", f"must be a LeaderPath, got {type(self.leader).__name__}")
        self._check_leader_limits(fail)

        robots = self.robots
        if isinstance(robots, (str, bytes, Mapping)) or not isinstance(robots, Iterable):
            fail("robots", "must be a sequence of RobotSpec")
        robots = tuple(robots)
        if not robots:
            fail("robots", "must list at least one robot")
        if len(robots) > MAX_ROBOTS:
            fail("robots", f"must list at most {MAX_ROBOTS} robots, got {len(robots)}")
        first: dict[str, int] = {}
        for k, robot in enumerate(robots):
            if not isinstance(robot, RobotSpec):
                fail(f"robots[{k}]", f"must be a RobotSpec, got {type(robot).__name__}")
            if robot.name in first:
                fail(
                    f"robots[{k}].name",
                    f"duplicate robot name {robot.name!r} (also robots[{first[robot.name]}])",
                )
            first[robot.name] = k
        known = list(first)
        for k, robot in enumerate(robots):
            for other in robot.neighbours:
                if other == robot.name:
                    fail(f"robots[{k}].neighbours", f"names the robot itself ({other!r})")
                if other not in first:
                    hint = _closest(other, known)
                    more = f"; did you mean {hint!r}?" if hint else ""
                    fail(
                        f"robots[{k}].neighbours",
                        f"unknown robot {other!r} (known: {_listing(known)}){more}",
                    )
        object.__setattr__(self, "robots", robots)

        obstacles = self.obstacles
        if isinstance(obstacles, (str, bytes, Mapping)) or not isinstance(obstacles, Iterable):
            fail("obstacles", "must be a sequence of ObstacleSpec")
        obstacles = tuple(obstacles)
        if len(obstacles) > MAX_OBSTACLES:
            fail("obstacles", f"must list at most {MAX_OBSTACLES} obstacles, got {len(obstacles)}")
        seen: dict[str, int] = {}
        for k, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, ObstacleSpec):
                fail(f"obstacles[{k}]", f"must be an ObstacleSpec, got {type(obstacle).__name__}")
            if obstacle.name in seen:
                fail(
                    f"obstacles[{k}].name",
                    f"duplicate obstacle name {obstacle.name!r} "
                    f"(also obstacles[{seen[obstacle.name]}])",
                )
            seen[obstacle.name] = k
        object.__setattr__(self, "obstacles", obstacles)

    def _check_mpc_limits(self, fail: Callable[[str, str], None]) -> None:
        for name, (limit, unit) in _MPC_LIMITS.items():
            value = getattr(self.mpc, name)
            if value is not None and value > limit:
                fail(f"mpc.{name}", f"must be at most {limit:g}{unit}, got {_describe(value)}")
        for f in fields(CostWeights):
            value = getattr(self.mpc.weights, f.name)
            if value > MAX_WEIGHT:
                fail(f"mpc.weights.{f.name}", f"must be at most {MAX_WEIGHT:g}, got {value!r}")
        if self.mpc.dt > self.duration:
            fail(
                "mpc.dt",
                f"must not exceed scenario.duration ({self.duration!r} s), got {self.mpc.dt!r}",
            )

    def _check_leader_limits(self, fail: Callable[[str, str], None]) -> None:
        for name, value in self.leader.params().items():
            if name not in _LEADER_LIMITS:
                continue
            limit, unit = _LEADER_LIMITS[name]
            array = np.abs(np.asarray(value, dtype=float))
            if array.size and float(array.max()) > limit:
                fail(f"leader.{name}", f"must lie within ±{limit:.0e} {unit}")
            if name == "points" and array.shape[0] > MAX_WAYPOINTS:
                fail("leader.points", f"must hold at most {MAX_WAYPOINTS} waypoints")
            if name in ("radius", "wavelength") and float(array.min()) < MIN_LENGTH:
                fail(f"leader.{name}", f"must be at least {MIN_LENGTH:g} m, got {value!r}")
        times = np.array([0.0, self.duration])
        with np.errstate(all="ignore"):
            position = np.asarray(self.leader.position(times), dtype=float)
            velocity = np.asarray(self.leader.velocity(times), dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            fail("leader", "the path's position or velocity is not finite within the duration")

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
        """Return the index of robot `name`; ValueError listing the known names otherwise."""
        for k, robot in enumerate(self.robots):
            if robot.name == name:
                return k
        raise ValueError(f"name: unknown robot {name!r} (known: {_listing(self.robot_names)})")

    def slot_positions(self, t: Any) -> np.ndarray:
        """Return the slots $p_r(t) + d_i$ [m] at times `t` [s]: shape ``t.shape + (n, 2)``."""
        return self.formation.slot_positions(self.leader.position(t))

    def obstacle_positions(self, t: Any) -> np.ndarray:
        """Return the obstacle centres [m] at times `t` [s]: shape ``t.shape + (m, 2)``."""
        times = np.asarray(t, dtype=float)
        if not self.obstacles:
            return np.zeros((*times.shape, 0, 2))
        return np.stack([o.position_at(times) for o in self.obstacles], axis=-2)

    def build_model(self) -> Any:
        """Build the robot model: `vompc_edu.models.make_model(model.name, **model.params)`."""
        make_model = _model_factory()
        if make_model is None:
            raise ImportError("vompc_edu.models is not available, cannot build the robot model")
        return make_model(self.model.name, **self.model.params)

    def initial_states(self, model: Any = None) -> np.ndarray:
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
            raise ScenarioError(self.source, "obstacles", "must be a sequence of obstacles")
        reader = _Reader(self.source)
        items = []
        for k, item in enumerate(obstacles):
            if isinstance(item, Mapping):
                item = _parse_obstacle(reader, dict(item), k)
            items.append(item)
        return self.replace(obstacles=tuple(items))

    def with_mpc(self, **changes: Any) -> Scenario:
        """Return a copy with some `MPCSettings` fields changed (``weights`` may be a mapping)."""
        known = {f.name for f in fields(MPCSettings)}
        for name in changes:
            if name not in known:
                hint = _closest(name, known)
                more = f", did you mean {hint!r}?" if hint else ""
                raise ScenarioError(self.source, f"mpc.{name}", f"unknown setting{more}")
        weights = changes.get("weights")
        if isinstance(weights, Mapping):
            for name in weights:
                if name not in {f.name for f in fields(CostWeights)}:
                    raise ScenarioError(self.source, f"mpc.weights.{name}", "unknown weight")
            changes["weights"] = dict(weights)
        try:
            mpc = self.mpc.with_changes(**changes)
        except (ValueError, TypeError) as exc:
            sub, reason = _split_field(str(exc), known)
            raise ScenarioError(self.source, f"mpc.{sub}" if sub else "mpc", reason) from None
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
        return header + _toml_dumps(self.to_dict())


# ---------------------------------------------------------------------------------------------
# TOML writing: tomli_w renders every scalar; arrays are kept on one line for readability


def _toml_scalar(value: Any) -> str:
    text = tomli_w.dumps({"v": value})
    return text[len("v = ") :].rstrip("\n")


def _toml_key(key: str) -> str:
    return key if _NAME_RE.fullmatch(key) else _toml_scalar(key)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _toml_inline(value: Any) -> str:
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_inline(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_inline(v) for v in value) + "]"
    return _toml_scalar(value)


def _toml_dumps(data: Mapping[str, Any]) -> str:
    lines: list[str] = []

    def table(path: list[str], content: Mapping[str, Any], header: str | None) -> None:
        if header is not None:
            if lines:
                lines.append("")
            lines.append(header)
        for key, value in content.items():
            if not isinstance(value, Mapping) and not _is_table_array(value):
                lines.append(f"{_toml_key(key)} = {_toml_inline(value)}")
        for key, value in content.items():
            dotted = ".".join(_toml_key(k) for k in [*path, key])
            if isinstance(value, Mapping):
                table([*path, key], value, f"[{dotted}]")
            elif _is_table_array(value):
                for item in value:
                    table([*path, key], item, f"[[{dotted}]]")

    table([], data, None)
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# the models module is optional at import time


def _models_module() -> Any:
    try:
        return importlib.import_module("vompc_edu.models")
    except ModuleNotFoundError as exc:
        if exc.name == "vompc_edu.models":
            return None
        raise


def _model_factory() -> Callable[..., Any] | None:
    return getattr(_models_module(), "make_model", None)


# ---------------------------------------------------------------------------------------------
# reading: type checks with field paths


class _Reader:
    """Type checks of raw TOML values, raising ScenarioError with the field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str | None, reason: str) -> None:
        raise ScenarioError(self.source, path or None, reason)

    def table(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(path, f"must be a table, got {_describe(value)}")
        return dict(value)

    def keys(
        self, table: Mapping[str, Any], path: str, allowed: Sequence[str], required: Sequence[str]
    ) -> None:
        for key in table:
            if key not in allowed:
                hint = _closest(str(key), allowed)
                where = field_path(path, str(key))
                if hint:
                    self.fail(where, f"unknown key, did you mean {hint!r}?")
                self.fail(where, f"unknown key (allowed: {', '.join(allowed)})")
        for key in required:
            if key not in table:
                self.fail(field_path(path, key), "missing required key")

    def array_of_tables(self, value: Any, path: str, limit: int) -> list[dict[str, Any]]:
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"must be an array of tables ([[{path}]]), got {_describe(value)}")
        if len(value) > limit:
            self.fail(path, f"must hold at most {limit} entries, got {len(value)}")
        return [self.table(item, f"{path}[{k}]") for k, item in enumerate(value)]

    def number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"must be a number, got {_describe(value)}")
        try:
            number = float(value)
        except OverflowError:
            self.fail(path, f"must be finite, got {_describe(value)}")
        if not math.isfinite(number):
            self.fail(path, f"must be finite, got {_describe(number)}")
        return number

    def integer(self, value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"must be an integer, got {_describe(value)}")
        if abs(value) > 2**63:
            self.fail(path, f"is out of range, got {_describe(value)}")
        return int(value)

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, f"must be true or false, got {_describe(value)}")
        return value

    def string(self, value: Any, path: str, *, allow_empty: bool = False) -> str:
        if not isinstance(value, str):
            self.fail(path, f"must be a string, got {_describe(value)}")
        if not value and not allow_empty:
            self.fail(path, "must not be empty")
        return value

    def vector(self, value: Any, path: str) -> list[float]:
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"must be an array of 2 numbers, got {_describe(value)}")
        if len(value) != 2:
            self.fail(path, f"must be an array of 2 numbers, got {len(value)} items")
        return [self.number(v, f"{path}[{k}]") for k, v in enumerate(value)]

    def strings(self, value: Any, path: str) -> list[str]:
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"must be an array of strings, got {_describe(value)}")
        return [self.string(v, f"{path}[{k}]") for k, v in enumerate(value)]

    def build(self, path: str, func: Callable[[], Any], known: Iterable[str]) -> Any:
        """Call a constructor; a ValueError naming one of `known` becomes ``path.field``."""
        try:
            return func()
        except ScenarioError:
            raise
        except (ValueError, TypeError) as exc:
            sub, reason = _split_field(str(exc), known)
            self.fail(f"{path}.{sub}" if sub else path, reason)


_TOP_KEYS = ("scenario", "model", "mpc", "leader", "robots", "obstacles")
_ROBOT_KEYS = tuple(f.name for f in fields(RobotSpec))
_ROBOT_REQUIRED = ("name", "position", "radius", "safety_radius", "offset")
_OBSTACLE_KEYS = tuple(f.name for f in fields(ObstacleSpec))
_OBSTACLE_REQUIRED = ("position", "radius")

# how each leader parameter is spelled in TOML
_LEADER_VALUE_KIND = {
    "start": "vector",
    "velocity": "vector",
    "center": "vector",
    "radius": "number",
    "speed": "number",
    "phase": "number",
    "clockwise": "bool",
    "amplitude": "number",
    "wavelength": "number",
    "points": "points",
    "loop": "bool",
}


def _mpc_kinds() -> dict[str, str]:
    """Value kind of every MPCSettings field, from its default."""
    kinds: dict[str, str] = {}
    for f in fields(MPCSettings):
        default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
        if isinstance(default, CostWeights):
            kinds[f.name] = "weights"
        elif isinstance(default, bool):
            kinds[f.name] = "bool"
        elif isinstance(default, int):
            kinds[f.name] = "int"
        elif isinstance(default, float) or default is None:
            kinds[f.name] = "number"
        elif isinstance(default, str):
            kinds[f.name] = "string"
        elif isinstance(default, tuple):
            kinds[f.name] = "strings"
        else:  # pragma: no cover - a new kind of setting needs a reader here
            raise TypeError(f"no TOML reader for MPCSettings.{f.name}")
    return kinds


_MPC_KINDS = _mpc_kinds()


def _parse_model(r: _Reader, value: Any) -> ModelSpec:
    table = r.table(value, "model")
    r.keys(table, "model", ("name", "params"), ("name",))
    name = r.string(table["name"], "model.name")
    params = r.table(table.get("params", {}), "model.params")
    return r.build("model", lambda: ModelSpec(name, params), ("name", "params"))


def _parse_mpc(r: _Reader, value: Any) -> MPCSettings:
    table = r.table(value, "mpc")
    r.keys(table, "mpc", tuple(_MPC_KINDS), ())
    values: dict[str, Any] = {}
    for key, raw in table.items():
        path = f"mpc.{key}"
        kind = _MPC_KINDS[key]
        if kind == "weights":
            weights = r.table(raw, path)
            names = tuple(f.name for f in fields(CostWeights))
            r.keys(weights, path, names, ())
            parsed = {k: r.number(v, f"{path}.{k}") for k, v in weights.items()}
            values[key] = r.build("mpc", lambda p=parsed: CostWeights(**p), ("weights",))
        elif kind == "bool":
            values[key] = r.boolean(raw, path)
        elif kind == "int":
            values[key] = r.integer(raw, path)
        elif kind == "number":
            values[key] = r.number(raw, path)
        elif kind == "string":
            values[key] = r.string(raw, path)
        else:
            values[key] = tuple(r.strings(raw, path))
    return r.build("mpc", lambda: MPCSettings(**values), tuple(_MPC_KINDS))


def _parse_leader(r: _Reader, value: Any) -> LeaderPath:
    table = r.table(value, "leader")
    if "kind" not in table:
        r.fail("leader.kind", f"missing required key (one of: {', '.join(LEADER_KINDS)})")
    kind = r.string(table["kind"], "leader.kind")
    cls = LEADER_KINDS.get(kind)
    if cls is None:
        hint = _closest(kind, LEADER_KINDS)
        more = f"; did you mean {hint!r}?" if hint else ""
        r.fail(
            "leader.kind",
            f"unknown leader kind {kind!r} (known: {', '.join(LEADER_KINDS)}){more}",
        )
    required = [p for p in cls.parameters if p not in cls.defaults]
    r.keys(table, "leader", ("kind", *cls.parameters), required)
    params: dict[str, Any] = {}
    for key in cls.parameters:
        if key not in table:
            continue
        raw, path = table[key], f"leader.{key}"
        kind_of = _LEADER_VALUE_KIND[key]
        if kind_of == "vector":
            params[key] = r.vector(raw, path)
        elif kind_of == "number":
            params[key] = r.number(raw, path)
        elif kind_of == "bool":
            params[key] = r.boolean(raw, path)
        else:
            if not isinstance(raw, (list, tuple)):
                r.fail(path, f"must be an array of [x, y] points, got {_describe(raw)}")
            if len(raw) > MAX_WAYPOINTS:
                r.fail(path, f"must hold at most {MAX_WAYPOINTS} waypoints, got {len(raw)}")
            params[key] = [r.vector(p, f"{path}[{k}]") for k, p in enumerate(raw)]
    return r.build("leader", lambda: make_leader(kind, **params), cls.parameters)


def _parse_robot(r: _Reader, table: dict[str, Any], k: int) -> RobotSpec:
    path = f"robots[{k}]"
    r.keys(table, path, _ROBOT_KEYS, _ROBOT_REQUIRED)
    values: dict[str, Any] = {
        "name": r.string(table["name"], f"{path}.name"),
        "position": r.vector(table["position"], f"{path}.position"),
    }
    if "heading" in table:
        values["heading"] = r.number(table["heading"], f"{path}.heading")
    if "velocity" in table:
        values["velocity"] = r.vector(table["velocity"], f"{path}.velocity")
    values["radius"] = r.number(table["radius"], f"{path}.radius")
    values["safety_radius"] = r.number(table["safety_radius"], f"{path}.safety_radius")
    values["offset"] = r.vector(table["offset"], f"{path}.offset")
    if "neighbours" in table:
        values["neighbours"] = r.strings(table["neighbours"], f"{path}.neighbours")
    return r.build(path, lambda: RobotSpec(**values), _ROBOT_KEYS)


def _parse_obstacle(r: _Reader, table: dict[str, Any], k: int) -> ObstacleSpec:
    path = f"obstacles[{k}]"
    r.keys(table, path, _OBSTACLE_KEYS, _OBSTACLE_REQUIRED)
    values: dict[str, Any] = {
        "name": r.string(table.get("name", f"obstacle{k + 1}"), f"{path}.name"),
        "position": r.vector(table["position"], f"{path}.position"),
    }
    if "velocity" in table:
        values["velocity"] = r.vector(table["velocity"], f"{path}.velocity")
    values["radius"] = r.number(table["radius"], f"{path}.radius")
    return r.build(path, lambda: ObstacleSpec(**values), _OBSTACLE_KEYS)


def _check_model(scenario: Scenario) -> None:
    """Build the model once and every initial state, when the models module is available."""
    module = _models_module()
    make_model = getattr(module, "make_model", None)
    if make_model is None:
        return
    name, params = scenario.model.name, dict(scenario.model.params)
    registry = getattr(module, "MODELS", None)
    if isinstance(registry, Mapping) and name not in registry:
        known = [str(k) for k in registry]
        hint = _closest(name, known)
        more = f"; did you mean {hint!r}?" if hint else ""
        raise ScenarioError(
            scenario.source,
            "model.name",
            f"unknown model {name!r} (known: {', '.join(known)}){more}",
        )
    try:
        model = make_model(name, **params)
    except Exception as exc:
        if params:
            try:
                make_model(name)
            except Exception as bare:
                raise ScenarioError(scenario.source, "model.name", _error_text(bare)) from None
            sub, reason = _split_field(_error_text(exc), params)
            field_path = f"model.params.{sub}" if sub else "model.params"
            raise ScenarioError(scenario.source, field_path, reason) from None
        raise ScenarioError(scenario.source, "model.name", _error_text(exc)) from None
    for k, robot in enumerate(scenario.robots):
        try:
            state = model.make_state(robot.position, robot.velocity, robot.heading)
        except Exception as exc:
            raise ScenarioError(scenario.source, f"robots[{k}]", _error_text(exc)) from None
        _check_integrable(scenario, model, state, k)


def _check_integrable(scenario: Scenario, model: Any, state: Any, k: int) -> None:
    """The controller's first guess, a zero-input rollout over the horizon, must stay finite.

    RK4 at the control period is only conditionally stable: an initial speed far above the
    model's top speed (an ASR at 26 m/s, its top speed 0.47 m/s, with its quadratic drag)
    makes it diverge, and the run could not take a single step.
    """
    rollout = getattr(model, "rollout", None)
    nu = getattr(model, "nu", None)
    if rollout is None or not isinstance(nu, int):
        return
    mpc = scenario.mpc
    try:
        rollout(state, np.zeros((mpc.horizon, nu)), mpc.dt, mpc.substeps or None)
    except ValueError as exc:
        robot = scenario.robots[k]
        speed = float(np.hypot(*robot.velocity))
        top = getattr(model, "max_speed", None)
        limit = f" (the model's top speed is {top():.3g} m/s)" if callable(top) else ""
        raise ScenarioError(
            scenario.source,
            f"robots[{k}].velocity",
            f"the {scenario.model.name} model cannot be integrated from this state at "
            f"dt = {mpc.dt:g} s, speed {speed:.3g} m/s{limit}: {_error_text(exc)}",
        ) from None


def _scenario_from_dict(data: Any, source: str) -> Scenario:
    r = _Reader(source)
    top = r.table(data, "")
    r.keys(top, "", _TOP_KEYS, ("scenario", "model", "leader", "robots"))
    meta = r.table(top["scenario"], "scenario")
    r.keys(meta, "scenario", ("name", "description", "duration"), ("name", "duration"))
    name = r.string(meta["name"], "scenario.name")
    description = r.string(meta.get("description", ""), "scenario.description", allow_empty=True)
    duration = r.number(meta["duration"], "scenario.duration")
    model = _parse_model(r, top["model"])
    mpc = _parse_mpc(r, top.get("mpc", {}))
    leader = _parse_leader(r, top["leader"])
    robots = [
        _parse_robot(r, table, k)
        for k, table in enumerate(r.array_of_tables(top["robots"], "robots", MAX_ROBOTS))
    ]
    obstacles = [
        _parse_obstacle(r, table, k)
        for k, table in enumerate(
            r.array_of_tables(top.get("obstacles", []), "obstacles", MAX_OBSTACLES)
        )
    ]
    scenario = Scenario(
        name=name,
        description=description,
        duration=duration,
        model=model,
        mpc=mpc,
        leader=leader,
        robots=tuple(robots),
        obstacles=tuple(obstacles),
        source=source,
    )
    _check_model(scenario)
    return scenario


# ---------------------------------------------------------------------------------------------
# public loading functions


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML mapping (as `tomllib` returns it) into a `Scenario`.

    Raises
    ------
    ScenarioError
        For any malformed input, with `source` and the field path in its one-line message.
    """
    source = _one_line(source) or "<dict>"
    try:
        return _scenario_from_dict(data, source)
    except ScenarioError:
        raise
    except RecursionError:
        raise ScenarioError(source, None, "input is nested too deeply") from None
    except Exception as exc:  # a safety net: malformed input must never surface as a traceback
        raise ScenarioError(
            source, None, f"internal error while validating ({type(exc).__name__}: {exc})"
        ) from exc


_TOML_WHERE = re.compile(r"\s*\((at line \d+, column \d+|at end of document)\)\s*$")


def _toml_message(exc: Exception) -> str:
    message = _one_line(exc)
    match = _TOML_WHERE.search(message)
    if match:
        what = message[: match.start()]
        what = what[:1].lower() + what[1:]
        return f"invalid TOML {match.group(1)}: {what}"
    return f"invalid TOML: {message}"


def parse_toml_text(
    text: str | bytes, source: str = "<upload>", error: type[ScenarioError] = ScenarioError
) -> dict:
    """The table of TOML text (str, or bytes that must be UTF-8) within `MAX_FILE_BYTES`.

    Every way the text can be unreadable (not UTF-8, too large, not TOML, nested too
    deeply, a number beyond Python's digit limit) raises `error(source, None, message)`
    with one readable line; the study loader passes its own error class.
    """
    if isinstance(text, (bytes, bytearray, memoryview)):
        raw = bytes(text)
        if len(raw) > MAX_FILE_BYTES:
            raise error(
                source, None, f"file too large ({len(raw)} bytes, at most {MAX_FILE_BYTES})"
            )
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise error(
                source, None, f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
            ) from None
    elif isinstance(text, str):
        if len(text) > MAX_FILE_BYTES:
            raise error(
                source, None, f"text too large ({len(text)} characters, at most {MAX_FILE_BYTES})"
            )
    else:
        raise error(source, None, f"expected TOML text (str or bytes), got {type(text).__name__}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(source, None, _toml_message(exc)) from None
    except RecursionError:
        raise error(source, None, "invalid TOML: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's digit limit
        raise error(source, None, f"invalid TOML: {_error_text(exc)}") from None


def scenario_from_toml(text: str | bytes, source: str = "<upload>") -> Scenario:
    """Parse and validate TOML text (str, or bytes that must be UTF-8).

    Raises
    ------
    ScenarioError
        For text that is not UTF-8, too large, not valid TOML or not a valid scenario.
    """
    source = _one_line(source) or "<upload>"
    return scenario_from_dict(parse_toml_text(text, source), source)


def _scenario_dir() -> Any:
    return resources.files(_SCENARIO_PACKAGE).joinpath(_SCENARIO_DIR)


def _packaged_names() -> list[str]:
    return sorted(
        entry.name[: -len(".toml")]
        for entry in _scenario_dir().iterdir()
        if entry.name.endswith(".toml") and entry.is_file()
    )


def packaged_scenario_path(name: str) -> Path:
    """Path of the packaged scenario file `name` (the file's stem, e.g. ``"paper_obstacles"``).

    Raises
    ------
    ScenarioError
        When no packaged scenario has this name (the message lists the packaged ones).
    """
    names = _packaged_names()
    if not isinstance(name, str) or name not in names:
        hint = _closest(name, names) if isinstance(name, str) else None
        more = f"; did you mean {hint!r}?" if hint else ""
        raise ScenarioError(
            None, None, f"unknown scenario {name!r} (packaged: {', '.join(names)}){more}"
        )
    return Path(str(_scenario_dir().joinpath(f"{name}.toml")))


def list_scenarios() -> list[tuple[str, str]]:
    """Return ``(name, description)`` of every packaged scenario, sorted by name."""
    out = []
    for name in _packaged_names():
        try:
            data = tomllib.loads(_scenario_dir().joinpath(f"{name}.toml").read_text("utf-8"))
            description = str(data.get("scenario", {}).get("description", ""))
        except (OSError, ValueError, AttributeError):
            description = ""
        out.append((name, description))
    return out


def read_toml_file(
    path: Path,
    source: str,
    error: type[ScenarioError] = ScenarioError,
    kind: str = "scenario file",
) -> bytes:
    """The bytes of a TOML file of at most `MAX_FILE_BYTES`, for `parse_toml_text`.

    A missing, unreadable or too large file raises `error(source, None, message)` with one
    readable line (`kind` names what a directory is not); the study loader passes its own
    error class and kind.
    """
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise error(source, None, "no such file") from None
    except IsADirectoryError:
        raise error(source, None, f"is a directory, not a {kind}") from None
    except PermissionError:
        raise error(source, None, "permission denied") from None
    except OSError as exc:
        raise error(source, None, f"cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(source, None, f"file too large (more than {MAX_FILE_BYTES} bytes)")
    return raw


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a packaged scenario by name (``"paper_obstacles"``) or a ``.toml`` file by path.

    A string is read as a path when it ends in ``.toml`` or contains a path separator, and
    as a packaged name otherwise. Messages name the file as given (packaged ones by their
    file name).

    Raises
    ------
    ScenarioError
        For an unknown name, an unreadable file or an invalid scenario.
    """
    if isinstance(name_or_path, os.PathLike):
        path = Path(name_or_path)
        return scenario_from_toml(read_toml_file(path, str(name_or_path)), str(name_or_path))
    if not isinstance(name_or_path, str):
        raise ScenarioError(
            None,
            None,
            f"expected a scenario name or path, got {type(name_or_path).__name__}",
        )
    if name_or_path.endswith(".toml") or "/" in name_or_path or os.sep in name_or_path:
        return scenario_from_toml(read_toml_file(Path(name_or_path), name_or_path), name_or_path)
    packaged_scenario_path(name_or_path)  # unknown names fail here, listing the known ones
    raw = _scenario_dir().joinpath(f"{name_or_path}.toml").read_bytes()
    return scenario_from_toml(raw, f"{name_or_path}.toml")
