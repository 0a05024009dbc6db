r"""Formation graph and virtual leader paths (the seed paper's section II-B).

A formation of $n$ robots is a directed communication graph with adjacency matrix
$\mathcal{A} = [a_{ij}]$ and one offset $d_i$ per robot: the position of robot $i$'s slot
relative to the virtual leader. The leader is a time-parametrised path $p_r(t)$ with
velocity $v_r(t) = \dot p_r(t)$; both are given analytically here, vectorised over arrays of
times.

Sign convention
---------------
The goal of Assumption 1 is $p_i - p_r \to d_{ir}$ and $p_i - p_j \to d_{ij}$, so robot
$i$'s slot is $p_r + d_i$ and the desired relative position to robot $j$ is
$d_{ij} = d_i - d_j$. The paper's eq. (6) writes the tracking error as
$x_{ir} = \tilde x_i + \Lambda_i - x_r$, which taken literally is zero at
$p_i = p_r - d_{ir}$ and contradicts the stated goal; this package follows the goal and uses

$$ x_{ir} = \tilde x_i - \Lambda_i - x_r, \qquad \Lambda_i = \operatorname{col}(d_i, 0). $$
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numba import njit

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, Bound, InputError

__all__ = [
    "LEADER_KINDS",
    "CirclePath",
    "Formation",
    "LeaderPath",
    "LinePath",
    "SinePath",
    "ValueEqual",
    "WaypointPath",
    "make_leader",
]


# ---------------------------------------------------------------------------------------------
# value equality of records holding arrays (also the scenario's records)


def _freeze(value: Any) -> Any:
    """Hashable, order-preserving image of a value, for equality of array-holding records."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.shape, tuple(value.ravel().tolist()))
    if isinstance(value, Mapping):
        return ("mapping", tuple(sorted((str(k), _freeze(v)) for k, v in value.items())))
    if isinstance(value, (list, tuple)):
        return ("sequence", tuple(_freeze(v) for v in value))
    return value


class ValueEqual:
    """Equality and hash by field values, arrays compared element-wise.

    Dataclasses holding numpy arrays cannot use the generated ``__eq__`` (the truth value of
    an array is ambiguous); classes using this mixin are declared with ``eq=False``. Fields
    declared with ``compare=False`` are ignored.
    """

    def _key(self) -> tuple[Any, ...]:
        return tuple(_freeze(getattr(self, f.name)) for f in fields(self) if f.compare)  # type: ignore[arg-type]

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float, copy=True)
    array.setflags(write=False)
    return array


def _times(t: Any) -> np.ndarray:
    if isinstance(t, bool | np.bool_):
        raise InputError("t", f"must be a number or an array of numbers, got {checks.describe(t)}")
    return checks.array(t, "t", (None,) * np.ndim(t), None)


@njit(cache=True)
def _line_reference_kernel(times, start, velocity, out):
    """`out[k] = (start + times[k] velocity, velocity)` for 1-D `times` (`LinePath`)."""
    for k in range(times.shape[0]):
        out[k, 0] = start[0] + times[k] * velocity[0]
        out[k, 1] = start[1] + times[k] * velocity[1]
        out[k, 2] = velocity[0]
        out[k, 3] = velocity[1]


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _fmt_vec(v: np.ndarray) -> str:
    return f"({_fmt(float(v[0]))}, {_fmt(float(v[1]))})"


# ---------------------------------------------------------------------------------------------
# formation graph


@dataclass(frozen=True, eq=False)
class Formation(ValueEqual):
    r"""Communication graph and formation offsets of $n$ robots (Assumption 1).

    Robot $i$'s slot is $p_r + d_i$ (module docstring: the sign convention used for the
    paper's eq. 6), and the desired relative position to robot $j$ is
    $d_{ij} = d_i - d_j$, the target of the formation term of eq. (5).

    Parameters
    ----------
    adjacency
        $(n, n)$ matrix of 0/1 entries with zero diagonal. ``adjacency[i, j] == 1`` means
        robot $i$ receives robot $j$'s information (its predicted trajectory), so the
        formation term of robot $i$ contains $a_{ij} \|p_i - p_j - d_{ij}\|^2$. Directed
        graphs are allowed.
    offsets
        $(n, 2)$ slot offsets $d_i$ [m] relative to the virtual leader.
    """

    adjacency: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        adjacency = checks.array(self.adjacency, "adjacency", (None, None), None)
        if adjacency.shape[0] != adjacency.shape[1]:
            raise InputError(
                "adjacency", f"must be a square (n, n) array, got shape {adjacency.shape}"
            )
        n = adjacency.shape[0]
        if n == 0:
            raise InputError("adjacency", "must describe at least one robot, got shape (0, 0)")
        bad = ~((adjacency == 0) | (adjacency == 1))
        if np.any(bad):
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise InputError(
                f"adjacency[{i}][{j}]", f"must be 0 or 1, got {float(adjacency[i, j])!r}"
            )
        loops = np.flatnonzero(np.diag(adjacency))
        if loops.size:
            k = int(loops[0])
            raise InputError(
                f"adjacency[{k}][{k}]", f"must be 0 (a zero diagonal), robot {k} lists itself"
            )
        offsets = checks.array(self.offsets, "offsets", (n, 2), "coordinate")
        object.__setattr__(self, "adjacency", _readonly(adjacency))
        object.__setattr__(self, "offsets", _readonly(offsets))

    @classmethod
    def from_neighbour_lists(cls, lists: Sequence[Sequence[int]], offsets: Any) -> Formation:
        """Build from neighbour lists: ``lists[i]`` are the robots whose information `i` receives.

        Parameters
        ----------
        lists
            One sequence of robot indices per robot; no index may repeat or name its own
            robot.
        offsets
            $(n, 2)$ slot offsets $d_i$ [m], $n$ = ``len(lists)``.
        """
        if isinstance(lists, (str, bytes)) or not isinstance(lists, Sequence):
            raise InputError(
                "lists", f"must be a sequence of index sequences, got {checks.describe(lists)}"
            )
        n = len(lists)
        if n == 0:
            raise InputError("lists", "must describe at least one robot")
        adjacency = np.zeros((n, n))
        for i, row in enumerate(lists):
            if isinstance(row, (str, bytes)) or not isinstance(row, Sequence):
                raise InputError(
                    f"lists[{i}]", f"must be a sequence of indices, got {checks.describe(row)}"
                )
            for j in row:
                j = checks.integer(j, f"lists[{i}]", Bound(0, n - 1, f"(robot indices of {n})"))
                if j == i:
                    raise InputError(f"lists[{i}]", f"names robot {i} itself")
                if adjacency[i, j]:
                    raise InputError(f"lists[{i}]", f"holds index {j} twice")
                adjacency[i, j] = 1.0
        return cls(adjacency, offsets)

    @classmethod
    def fully_connected(cls, offsets: Any) -> Formation:
        """Every robot receives every other robot's information."""
        offsets = checks.array(offsets, "offsets", (None, 2), "coordinate")
        if offsets.shape[0] == 0:
            raise InputError("offsets", "must describe at least one robot, got shape (0, 2)")
        n = offsets.shape[0]
        return cls(np.ones((n, n)) - np.eye(n), offsets)

    @property
    def n_robots(self) -> int:
        """Number of robots $n$."""
        return int(self.adjacency.shape[0])

    def _index(self, i: Any, name: str) -> int:
        return checks.integer(i, name, Bound(0, self.n_robots - 1, "(robot indices)"))

    def neighbours(self, i: int) -> tuple[int, ...]:
        """Return the indices $j$ with $a_{ij} = 1$ (robots whose information `i` receives)."""
        i = self._index(i, "i")
        return tuple(int(j) for j in np.flatnonzero(self.adjacency[i]))

    def relative_offset(self, i: int, j: int) -> np.ndarray:
        """Desired $p_i - p_j$ [m]: the paper's $d_{ij} = d_i - d_j$, shape (2,)."""
        i = self._index(i, "i")
        j = self._index(j, "j")
        return self.offsets[i] - self.offsets[j]

    def laplacian(self) -> np.ndarray:
        r"""Graph Laplacian $L = \operatorname{diag}(\mathcal{A}\mathbf{1}) - \mathcal{A}$.

        Row $i$ holds robot $i$'s in-degree on the diagonal, so every row sums to zero.
        """
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    def is_connected(self) -> bool:
        """Whether the robot-to-robot graph is weakly connected (edge directions ignored).

        Every robot also receives the virtual leader (Assumption 1), so each one is anchored
        to its slot by the tracking term whatever this returns; a disconnected graph only
        means the formation term of eq. (5) does not couple all robots.
        """
        undirected = (self.adjacency + self.adjacency.T) > 0
        seen = {0}
        frontier = [0]
        while frontier:
            k = frontier.pop()
            for j in np.flatnonzero(undirected[k]):
                if int(j) not in seen:
                    seen.add(int(j))
                    frontier.append(int(j))
        return len(seen) == self.n_robots

    def slot_positions(self, leader_position: Any) -> np.ndarray:
        """Slot positions $p_r + d_i$ [m]: ``(..., 2)`` leader positions to ``(..., n, 2)``."""
        ndim = max(np.ndim(leader_position), 1)
        p = checks.array(leader_position, "leader_position", (None,) * (ndim - 1) + (2,), None)
        return p[..., None, :] + self.offsets


# ---------------------------------------------------------------------------------------------
# virtual leader paths


class LeaderPath(ABC):
    r"""A virtual leader trajectory $p_r(t)$ [m] with analytic velocity $v_r(t)$ [m/s].

    `position` and `velocity` accept a scalar time or an array of times [s] of any shape
    and return arrays of shape ``t.shape + (2,)``. Instances are immutable and compare
    equal when kind and parameters are equal.
    """

    kind: ClassVar[str]
    """Name of the path in scenario files (``[leader] kind = ...``)."""
    parameters: ClassVar[tuple[str, ...]]
    """Parameter names, as the constructor and the scenario file spell them."""
    defaults: ClassVar[dict[str, Any]] = {}
    """Parameters that may be omitted, with their default values."""

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable; use replace()")

    def _set(self, **values: Any) -> None:
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """Parameters by name (arrays are read-only copies)."""

    @abstractmethod
    def position(self, t: Any) -> np.ndarray:
        """Leader position $p_r(t)$ [m], shape ``t.shape + (2,)``."""

    @abstractmethod
    def velocity(self, t: Any) -> np.ndarray:
        r"""Leader velocity $v_r(t) = \dot p_r(t)$ [m/s], shape ``t.shape + (2,)``."""

    def reference_into(self, times: np.ndarray, out: np.ndarray) -> None:
        """Write $p_r$ [m] and $v_r$ [m/s] at `times` [s] into `out (..., 4)`, unchecked.

        For a caller that has checked `times` (finite floats within the time bounds), as
        the controller has for its horizon at every step; `position` and `velocity` check
        their argument first.
        """
        out[..., :2] = self._position_at(times)
        out[..., 2:] = self._velocity_at(times)

    def _position_at(self, times: np.ndarray) -> np.ndarray:
        return self.position(times)

    def _velocity_at(self, times: np.ndarray) -> np.ndarray:
        return self.velocity(times)

    @abstractmethod
    def max_speed(self) -> float:
        r"""Largest leader speed $\max_t \|v_r(t)\|$ [m/s]."""

    @abstractmethod
    def describe(self) -> str:
        """One line for humans."""

    def to_dict(self) -> dict[str, Any]:
        """Return the ``[leader]`` table of a scenario file: ``kind`` and every parameter."""
        data: dict[str, Any] = {"kind": self.kind}
        for name, value in self.params().items():
            data[name] = value.tolist() if isinstance(value, np.ndarray) else value
        return data

    def replace(self, **changes: Any) -> LeaderPath:
        """Return a copy of the same kind with some parameters changed (validated again)."""
        return make_leader(self.kind, **{**self.params(), **changes})

    def _key(self) -> tuple[Any, ...]:
        return (self.kind, _freeze(self.params()))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LeaderPath):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        args = ", ".join(
            f"{k}={v.tolist() if isinstance(v, np.ndarray) else v!r}"
            for k, v in self.params().items()
        )
        return f"{type(self).__name__}({args})"


class LinePath(LeaderPath):
    r"""Straight line at constant velocity: $p_r(t) = p_0 + v\,t$, $v_r(t) = v$.

    Parameters
    ----------
    start
        $p_0$ [m], the position at $t = 0$.
    velocity
        $v$ [m/s]; zero gives a stationary leader. Stored as `mean_velocity`.
    """

    kind: ClassVar[str] = "line"
    parameters: ClassVar[tuple[str, ...]] = ("start", "velocity")

    start: np.ndarray
    mean_velocity: np.ndarray

    def __init__(self, start: Any, velocity: Any) -> None:
        self._set(
            start=checks.vector(start, "start", "coordinate"),
            mean_velocity=checks.vector(velocity, "velocity", "velocity"),
        )

    def params(self) -> dict[str, Any]:  # noqa: D102
        return {"start": self.start, "velocity": self.mean_velocity}

    def position(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._position_at(_times(t))

    def velocity(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._velocity_at(_times(t))

    def reference_into(self, times: np.ndarray, out: np.ndarray) -> None:  # noqa: D102
        # the controller's horizon at every step (the kernel writes `out` unchecked)
        if times.ndim == 1 and out.shape == (times.shape[0], 4) and out.flags.c_contiguous:
            _line_reference_kernel(times, self.start, self.mean_velocity, out)
            return
        super().reference_into(times, out)

    def _position_at(self, times: np.ndarray) -> np.ndarray:
        return self.start + times[..., None] * self.mean_velocity

    def _velocity_at(self, times: np.ndarray) -> np.ndarray:
        velocity = np.empty((*times.shape, 2))
        velocity[...] = self.mean_velocity
        return velocity

    def max_speed(self) -> float:  # noqa: D102
        return float(np.hypot(*self.mean_velocity))

    def describe(self) -> str:  # noqa: D102
        return (
            f"line from {_fmt_vec(self.start)} m at {_fmt_vec(self.mean_velocity)} m/s "
            f"({_fmt(self.max_speed())} m/s)"
        )


class CirclePath(LeaderPath):
    r"""Circle at constant speed.

    $$ \theta(t) = \phi + \sigma \frac{s}{R} t, \qquad
       p_r(t) = c + R \begin{bmatrix}\cos\theta \\ \sin\theta\end{bmatrix}, \qquad
       v_r(t) = \sigma s \begin{bmatrix}-\sin\theta \\ \cos\theta\end{bmatrix} $$

    with $\sigma = -1$ when `clockwise`, else $+1$.

    Parameters
    ----------
    center
        $c$ [m].
    radius
        $R > 0$ [m].
    speed
        $s \ge 0$ [m/s], along the circle.
    phase
        $\phi$ [rad], the polar angle of the start point about `center` (0 is to the east).
    clockwise
        Direction of travel (seen from above, z up).
    """

    kind: ClassVar[str] = "circle"
    parameters: ClassVar[tuple[str, ...]] = ("center", "radius", "speed", "phase", "clockwise")
    defaults: ClassVar[dict[str, Any]] = {"phase": 0.0, "clockwise": False}

    center: np.ndarray
    radius: float
    speed: float
    phase: float
    clockwise: bool

    def __init__(
        self,
        center: Any,
        radius: float,
        speed: float,
        phase: float = 0.0,
        clockwise: bool = False,
    ) -> None:
        self._set(
            center=checks.vector(center, "center", "coordinate"),
            radius=checks.number(radius, "radius", "length", positive=True),
            speed=checks.number(speed, "speed", "speed", nonnegative=True),
            phase=checks.number(phase, "phase", "angle"),
            clockwise=checks.flag(clockwise, "clockwise"),
        )

    def params(self) -> dict[str, Any]:  # noqa: D102
        return {
            "center": self.center,
            "radius": self.radius,
            "speed": self.speed,
            "phase": self.phase,
            "clockwise": self.clockwise,
        }

    @property
    def angular_rate(self) -> float:
        r"""Signed $\dot\theta = \sigma s / R$ [rad/s]."""
        sign = -1.0 if self.clockwise else 1.0
        return sign * self.speed / self.radius

    def position(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._position_at(_times(t))

    def velocity(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._velocity_at(_times(t))

    def _position_at(self, times: np.ndarray) -> np.ndarray:
        theta = self.phase + self.angular_rate * times
        return self.center + self.radius * np.stack([np.cos(theta), np.sin(theta)], axis=-1)

    def _velocity_at(self, times: np.ndarray) -> np.ndarray:
        theta = self.phase + self.angular_rate * times
        rate = self.angular_rate * self.radius
        return rate * np.stack([-np.sin(theta), np.cos(theta)], axis=-1)

    def max_speed(self) -> float:  # noqa: D102
        return self.speed

    def describe(self) -> str:  # noqa: D102
        turn = "clockwise" if self.clockwise else "counter-clockwise"
        period = f", period {_fmt(2 * math.pi * self.radius / self.speed)} s" if self.speed else ""
        return (
            f"circle of radius {_fmt(self.radius)} m about {_fmt_vec(self.center)} m at "
            f"{_fmt(self.speed)} m/s, {turn}{period}"
        )


class SinePath(LeaderPath):
    r"""Advance at a constant mean velocity with a lateral sine.

    With $e = v / \|v\|$, the left normal $n = (-e_y, e_x)$ and $k = 2\pi/\lambda$:

    $$ p_r(t) = p_0 + v t + A \sin(k \|v\| t)\, n, \qquad
       v_r(t) = v + A k \|v\| \cos(k \|v\| t)\, n, $$

    so the peak speed is $\|v\| \sqrt{1 + (A k)^2}$.

    Parameters
    ----------
    start
        $p_0$ [m], the position at $t = 0$ (on the centre line).
    velocity
        Mean velocity $v \ne 0$ [m/s]. Stored as `mean_velocity`.
    amplitude
        $A \ge 0$ [m], lateral deviation to the left first.
    wavelength
        $\lambda > 0$ [m], along the centre line.
    """

    kind: ClassVar[str] = "sine"
    parameters: ClassVar[tuple[str, ...]] = ("start", "velocity", "amplitude", "wavelength")

    start: np.ndarray
    mean_velocity: np.ndarray
    amplitude: float
    wavelength: float

    def __init__(self, start: Any, velocity: Any, amplitude: float, wavelength: float) -> None:
        velocity = checks.vector(velocity, "velocity", "velocity")
        if not np.any(velocity):
            raise InputError("velocity", "must be non-zero (it sets the direction of the sine)")
        self._set(
            start=checks.vector(start, "start", "coordinate"),
            mean_velocity=velocity,
            amplitude=checks.number(amplitude, "amplitude", "distance", nonnegative=True),
            wavelength=checks.number(wavelength, "wavelength", "length", positive=True),
        )

    def params(self) -> dict[str, Any]:  # noqa: D102
        return {
            "start": self.start,
            "velocity": self.mean_velocity,
            "amplitude": self.amplitude,
            "wavelength": self.wavelength,
        }

    def _frame(self) -> tuple[float, np.ndarray, float]:
        speed = float(np.hypot(*self.mean_velocity))
        e = self.mean_velocity / speed
        normal = np.array([-e[1], e[0]])
        return speed, normal, 2.0 * math.pi / self.wavelength

    def position(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._position_at(_times(t))

    def velocity(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._velocity_at(_times(t))

    def _position_at(self, times: np.ndarray) -> np.ndarray:
        speed, normal, k = self._frame()
        lateral = self.amplitude * np.sin(k * speed * times)
        return self.start + times[..., None] * self.mean_velocity + lateral[..., None] * normal

    def _velocity_at(self, times: np.ndarray) -> np.ndarray:
        speed, normal, k = self._frame()
        lateral_rate = self.amplitude * k * speed * np.cos(k * speed * times)
        return self.mean_velocity + lateral_rate[..., None] * normal

    def max_speed(self) -> float:  # noqa: D102
        speed, _, k = self._frame()
        return speed * math.hypot(1.0, self.amplitude * k)

    def describe(self) -> str:  # noqa: D102
        return (
            f"sine from {_fmt_vec(self.start)} m at mean {_fmt_vec(self.mean_velocity)} m/s, "
            f"amplitude {_fmt(self.amplitude)} m, wavelength {_fmt(self.wavelength)} m "
            f"(peak {_fmt(self.max_speed())} m/s)"
        )


class WaypointPath(LeaderPath):
    r"""Constant speed along a polyline through waypoints $q_0, \dots, q_{m-1}$.

    The arc length travelled is $\ell = s\,t$. Without `loop`, $\ell$ is clipped to
    $[0, L]$ ($L$ the polyline length): the leader waits at $q_0$ for $t < 0$ and holds
    $q_{m-1}$ with zero velocity once it arrives at $t = L/s$. With `loop`, the closing
    segment $q_{m-1} \to q_0$ is added (skipped when $q_{m-1} = q_0$) and $\ell$ is taken
    modulo the lap length. On each segment the velocity is $s$ times the segment's unit
    direction; it jumps at the waypoints.

    Parameters
    ----------
    points
        $(m, 2)$ waypoints [m], $m \ge 2$, consecutive points distinct.
    speed
        $s > 0$ [m/s].
    loop
        Return to the first waypoint and repeat.
    """

    kind: ClassVar[str] = "waypoints"
    parameters: ClassVar[tuple[str, ...]] = ("points", "speed", "loop")
    defaults: ClassVar[dict[str, Any]] = {"loop": False}

    points: np.ndarray
    speed: float
    loop: bool
    # derived from the parameters in `__init__`
    _vertices: np.ndarray
    """Polyline vertices $(k, 2)$ [m]: the waypoints, closed when looping."""
    _directions: np.ndarray
    """Unit direction $(k - 1, 2)$ of each segment."""
    _cumulative: np.ndarray
    """Arc length $(k,)$ [m] at each vertex, from 0 to $L$."""

    def __init__(self, points: Any, speed: float, loop: bool = False) -> None:
        if isinstance(points, (list, tuple)) and len(points) > BOUNDS["waypoints"].high:
            most = BOUNDS["waypoints"].high
            raise InputError("points", f"must hold at most {most:g} waypoints, got {len(points)}")
        array = checks.array(points, "points", (None, 2), "coordinate")
        if array.shape[0] < BOUNDS["waypoints"].low:
            least = BOUNDS["waypoints"].low
            raise InputError(
                "points", f"must hold at least {least:g} waypoints, got {array.shape[0]}"
            )
        same = np.flatnonzero(np.all(array[1:] == array[:-1], axis=1))
        if same.size:
            k = int(same[0]) + 1
            raise InputError(
                f"points[{k}]", f"repeats points[{k - 1}]; consecutive waypoints must differ"
            )
        self._set(
            points=_readonly(array),
            speed=checks.number(speed, "speed", "speed", positive=True),
            loop=checks.flag(loop, "loop"),
        )
        vertices = array
        if self.loop and np.any(array[-1] != array[0]):
            vertices = np.vstack([array, array[:1]])
        seg = np.diff(vertices, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        self._set(
            _vertices=vertices,
            _directions=seg / lengths[:, None],
            _cumulative=np.concatenate([[0.0], np.cumsum(lengths)]),
        )

    def params(self) -> dict[str, Any]:  # noqa: D102
        return {"points": self.points, "speed": self.speed, "loop": self.loop}

    @property
    def length(self) -> float:
        """Polyline length $L$ [m] (one lap when looping)."""
        return float(self._cumulative[-1])

    def _arc(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc length, segment index and a 'moving' mask for checked `times`."""
        ell = self.speed * times
        if self.loop:
            ell = np.mod(ell, self.length)
            moving = np.ones(ell.shape, dtype=bool)
        else:
            moving = (ell >= 0.0) & (ell < self.length)
            ell = np.clip(ell, 0.0, self.length)
        n_seg = self._directions.shape[0]
        seg = np.clip(np.searchsorted(self._cumulative, ell, side="right") - 1, 0, n_seg - 1)
        return ell, seg, moving

    def position(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._position_at(_times(t))

    def velocity(self, t: Any) -> np.ndarray:  # noqa: D102
        return self._velocity_at(_times(t))

    def _position_at(self, times: np.ndarray) -> np.ndarray:
        ell, seg, _ = self._arc(times)
        along = ell - self._cumulative[seg]
        return self._vertices[seg] + along[..., None] * self._directions[seg]

    def _velocity_at(self, times: np.ndarray) -> np.ndarray:
        _, seg, moving = self._arc(times)
        return np.where(moving[..., None], self.speed * self._directions[seg], 0.0)

    def max_speed(self) -> float:  # noqa: D102
        return self.speed

    def describe(self) -> str:  # noqa: D102
        mode = (
            f"looping, {_fmt(self.length)} m per lap"
            if self.loop
            else (f"{_fmt(self.length)} m, arriving at {_fmt(self.length / self.speed)} s")
        )
        return f"{self.points.shape[0]} waypoints at {_fmt(self.speed)} m/s, {mode}"


LEADER_KINDS: dict[str, type[LeaderPath]] = {
    cls.kind: cls for cls in (LinePath, CirclePath, SinePath, WaypointPath)
}
"""Leader path classes by the ``kind`` used in scenario files."""


def make_leader(kind: str, **params: Any) -> LeaderPath:
    """Build a leader path by kind (``line``, ``circle``, ``sine``, ``waypoints``).

    Raises
    ------
    InputError
        For an unknown kind (the message lists the known ones), an unknown or missing
        parameter, or an invalid parameter value, the parameter as its field.
    """
    cls = LEADER_KINDS[checks.choice(kind, "kind", list(LEADER_KINDS))]
    expected = ", ".join(cls.parameters)
    for name in params:
        if name not in cls.parameters:
            raise InputError(
                checks.field_path(None, str(name)),
                f"is not a parameter of a {kind} path (parameters: {expected})",
            )
    for name in cls.parameters:
        if name not in params and name not in cls.defaults:
            raise InputError(name, f"is required for a {kind} path (parameters: {expected})")
    return cls(**params)
