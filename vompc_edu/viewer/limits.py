"""What the viewer accepts: the bounds of its fields and the size of a session it runs.

The library accepts more (`vompc_edu.checks.BOUNDS`); these tighter bounds keep one browser
session interactive. A field's bound is a `checks.Bound`, so a refused value reads like any
other input error of the package (``speed: must be between 0 and 50, got 80.0``).
"""

from __future__ import annotations

from vompc_edu import checks
from vompc_edu.checks import Bound, InputError

__all__ = [
    "FIELD_BOUNDS",
    "MAX_COORDINATE_GUI",
    "MAX_HORIZON_GUI",
    "MAX_OBSTACLES_GUI",
    "MAX_RADIUS_GUI",
    "MAX_ROBOTS_GUI",
    "MAX_SCALE_GUI",
    "MAX_SPEED_FACTOR",
    "MAX_SPEED_GUI",
    "MAX_TAU_GUI",
    "MAX_TIME_LIMIT_GUI",
    "MAX_WEIGHT_GUI",
    "WEIGHT_FIELDS",
    "Refused",
    "check_scenario",
    "number",
    "vector",
]

MAX_SPEED_FACTOR = 50.0
"""Largest accepted simulation speed [simulated s per wall s]."""
MAX_OBSTACLES_GUI = 64
"""Most obstacles the GUI lets a session hold (also for an uploaded scenario)."""
MAX_ROBOTS_GUI = 40
"""Most robots of a scenario the viewer loads."""
MAX_HORIZON_GUI = 200
"""Longest horizon `N` the GUI accepts (the library accepts more; a team solve at `N = 200`
already takes most of a second with the default solver)."""
MAX_COORDINATE_GUI = 1e4
"""Largest obstacle coordinate the GUI accepts [m]: the gizmo's translation limits."""
MAX_SPEED_GUI = min(100.0, checks.BOUNDS["velocity"].high)
"""Largest obstacle speed component typed in the GUI [m/s]."""
MAX_RADIUS_GUI = 100.0
"""Largest obstacle radius typed in the GUI [m]."""
MAX_SCALE_GUI = 100.0
"""Largest drawing scale of velocities [m per m/s]."""
MAX_TAU_GUI = 1e3
"""Largest VO horizon `tau` the GUI accepts [s]."""
MAX_WEIGHT_GUI = 1e6
"""Largest cost weight the GUI accepts (the defaults lie between 0.05 and 1e4)."""
MAX_TIME_LIMIT_GUI = 60.0
"""Largest solver time limit the GUI accepts [s]."""

WEIGHT_FIELDS = ("position", "velocity", "formation", "input", "slack")
"""The cost weights the GUI edits (`vompc_edu.settings.CostWeights`)."""

FIELD_BOUNDS: dict[str, Bound] = {
    "speed": Bound(0.0, MAX_SPEED_FACTOR, "×"),
    "scale": Bound(0.0, MAX_SCALE_GUI, "m per m/s"),
    "position": Bound(-MAX_COORDINATE_GUI, MAX_COORDINATE_GUI, "m"),
    "velocity": Bound(-MAX_SPEED_GUI, MAX_SPEED_GUI, "m/s"),
    "radius": Bound(0.0, MAX_RADIUS_GUI, "m"),
    "horizon": Bound(1, MAX_HORIZON_GUI, "steps"),
    "tau": Bound(0.0, MAX_TAU_GUI, "s"),
    "time limit": Bound(0.0, MAX_TIME_LIMIT_GUI, "s"),
    "weight": Bound(0.0, MAX_WEIGHT_GUI),
}
"""The bound of each number field of the GUI, by the field's name in messages."""


class Refused(InputError):
    """An edit that the viewer did not apply; its message is shown in the GUI.

    `Refused("text")` carries a whole message; `Refused(field, reason)` one in the package's
    grammar (``field: reason``), as every `checks` error does.
    """

    def __init__(self, field: str | None, reason: str | None = None, source: str | None = None):
        if reason is None:
            field, reason = None, field or ""
        super().__init__(field, reason, source)


def check_scenario(scenario) -> None:
    """Refuse a scenario beyond what the viewer runs interactively (see the `MAX_*_GUI`)."""
    s = scenario.mpc
    tests = (
        (len(scenario.robots) <= MAX_ROBOTS_GUI, f"at most {MAX_ROBOTS_GUI} robots"),
        (len(scenario.obstacles) <= MAX_OBSTACLES_GUI, f"at most {MAX_OBSTACLES_GUI} obstacles"),
        (s.horizon <= MAX_HORIZON_GUI, f"a horizon of at most {MAX_HORIZON_GUI}"),
        (s.tau <= MAX_TAU_GUI, f"a VO horizon tau of at most {MAX_TAU_GUI:g} s"),
        (
            s.time_limit is None or s.time_limit <= MAX_TIME_LIMIT_GUI,
            f"a time limit of at most {MAX_TIME_LIMIT_GUI:g} s",
        ),
        (
            all(getattr(s.weights, w) <= MAX_WEIGHT_GUI for w in WEIGHT_FIELDS),
            f"cost weights of at most {MAX_WEIGHT_GUI:g}",
        ),
    )
    for ok, text in tests:
        if not ok:
            raise Refused(f"{scenario.name}: the viewer runs scenarios with {text}")


def number(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    """The GUI field `name`'s `value` as a float within `FIELD_BOUNDS[name]`, or `InputError`."""
    bound = FIELD_BOUNDS["weight" if name.startswith("weight") else name]
    return checks.number(value, name, bound, positive=positive, nonnegative=nonnegative)


def vector(name: str, value) -> tuple[float, float]:
    """The GUI field `name`'s `value` as two floats within `FIELD_BOUNDS[name]`."""
    x, y = checks.vector(value, name, FIELD_BOUNDS[name])
    return float(x), float(y)
