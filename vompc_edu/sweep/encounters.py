r"""Random encounters of a study: obstacles drawn per seed to meet the formation.

Obstacle $j$ targets robot $i$ (drawn uniformly) at its arrival time $t_a$: with the
leader's direction of travel $\hat e_r = v_r(t_a) / \|v_r(t_a)\|$, the obstacle moves along
$\hat e = R(\theta)\, \hat e_r$ ($\theta$ the drawn heading, 180 deg is head-on) at speed
$s = f\, v_{max}$ ($f$ the drawn fraction of the model's top speed `max_speed()`), and passes
at time $t_a$ through the aim point
$$a = p_r(t_a) + d_i + \delta\, \hat n, \qquad \hat n = R(90^\circ)\, \hat e,$$
$\delta$ the drawn lateral offset [m]. So $p_{obs}(0) = a - s\, \hat e\, t_a$: were the
robot exactly on its slot, the two centres would be $|\delta|$ apart at $t_a$, a collision
whenever $|\delta|$ is below the sum of the body radii. Draws whose start leaves less than
`min_clearance` [m] between the obstacle and any robot's safety disc are redrawn.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, InputError
from vompc_edu.scenario import Scenario

__all__ = ["MAX_ENCOUNTER_OBSTACLES", "PLACEMENT_ATTEMPTS", "EncounterSpec"]

MAX_ENCOUNTER_OBSTACLES = int(BOUNDS["encounter_obstacles"].high)
"""Most obstacles of one encounter (`BOUNDS["encounter_obstacles"]`)."""
PLACEMENT_ATTEMPTS = 1000
"""Draws tried per obstacle before the encounter is declared impossible."""

# the bound of each drawn range, in `BOUNDS`
_RANGE_BOUNDS = {
    "speed": "speed_fraction",
    "radius": "obstacle_radius",
    "arrival": "interval",
    "distance": "path_length",
    "heading": "heading_deg",
    "offset": "lateral_offset",
}


def _pair(value: Any, name: str, bound: str, *, integer: bool = False) -> tuple[Any, Any]:
    """A range `(low, high)` from a number (a fixed value) or a pair `[low, high]`."""
    one = checks.integer if integer else checks.number
    if isinstance(value, (int, float, np.number)) and not isinstance(value, (bool, np.bool_)):
        value = (value, value)
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or len(value) != 2:
        what = "an integer" if integer else "a number"
        unit = BOUNDS[bound].unit
        raise InputError(
            name,
            f"must be {what} or [low, high]{f' ({unit})' if unit else ''}, "
            f"got {checks.describe(value)}",
        )
    low, high = one(value[0], f"{name}[0]", bound), one(value[1], f"{name}[1]", bound)
    if low > high:
        raise InputError(name, f"must be [low, high] with low <= high, got [{low:g}, {high:g}]")
    return (low, high)


@dataclass(frozen=True)
class EncounterSpec:
    """How random obstacles are drawn for each seed (module docstring for the geometry).

    Every range is `(low, high)`, drawn uniformly; `low == high` fixes the value, and a
    single number is read as that fixed range.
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
        set_ = object.__setattr__
        set_(self, "count", _pair(self.count, "count", "encounter_obstacles", integer=True))
        if (self.arrival is None) == (self.distance is None):
            raise InputError("arrival", "give exactly one of arrival and distance")
        for name, bound in _RANGE_BOUNDS.items():
            if getattr(self, name) is not None:
                set_(self, name, _pair(getattr(self, name), name, bound))
        if self.distance is not None and self.speed[0] <= 0:
            raise InputError("speed", "must be positive when the encounter is set by distance")
        set_(self, "min_clearance", checks.number(self.min_clearance, "min_clearance", "clearance"))
        set_(self, "keep_obstacles", checks.flag(self.keep_obstacles, "keep_obstacles"))

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> EncounterSpec:
        """Read an ``[encounters]`` table: `distance` replaces the default `arrival`."""
        checks.keys(table, None, ENCOUNTER_KEYS)
        if "arrival" in table and "distance" in table:
            raise InputError("distance", "give either arrival or distance, not both")
        data = dict(table)
        if "distance" in data:
            data["arrival"] = None
        return cls(**data)

    def with_changes(self, **changes: Any) -> EncounterSpec:
        """A copy with some fields changed; a new `arrival` drops `distance` and vice versa."""
        changes = dict(changes)
        if "distance" in changes and "arrival" not in changes:
            changes["arrival"] = None
        if "arrival" in changes and "distance" not in changes:
            changes["distance"] = None
        return dataclasses.replace(self, **changes)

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
        vmax = checks.number(vmax, "vmax", positive=True)
        n_robots = len(scenario.robots)
        starts = np.array([r.position for r in scenario.robots], dtype=float)
        safety = np.array([r.safety_radius for r in scenario.robots], dtype=float)
        offsets = np.array([r.offset for r in scenario.robots], dtype=float)
        taken = {o.name for o in scenario.obstacles} if self.keep_obstacles else set()
        count = int(rng.integers(self.count[0], self.count[1] + 1))
        placed = []
        window = self.arrival if self.arrival is not None else self.distance
        assert window is not None, "__post_init__ requires one of arrival and distance"
        for j in range(count):
            for _attempt in range(PLACEMENT_ATTEMPTS):
                target = int(rng.integers(n_robots))
                fraction = float(rng.uniform(*self.speed))
                heading = float(rng.uniform(*self.heading))
                radius = float(rng.uniform(*self.radius))
                when = float(rng.uniform(*window))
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
                raise InputError(
                    "min_clearance",
                    f"could not place obstacle {j + 1} at least {self.min_clearance:g} m "
                    f"from every robot in {PLACEMENT_ATTEMPTS} draws",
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


ENCOUNTER_KEYS = tuple(f.name for f in fields(EncounterSpec))
"""The keys of an ``[encounters]`` table."""
