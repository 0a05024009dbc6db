"""The viewer's GUI panel: its controls, and the tables that say what each one does.

`build_gui` adds every control and returns them as attributes of one namespace. `FIELDS`
maps each input field to how its value is read (`parse`, which raises `InputError` with
the message shown in the GUI) and which `ViewerApp` method applies it; `ACTIONS` maps
each queued action (a button, an upload, `ViewerApp.request`) to its handler. The order of
`FIELDS` is the order in which one tick applies the fields it found edited.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from vompc_edu import checks
from vompc_edu.backends import available_solvers
from vompc_edu.scenario import list_scenarios
from vompc_edu.settings import BACKEND_NAMES, CostWeights
from vompc_edu.sim import CONTROLLER_KINDS
from vompc_edu.viewer import limits
from vompc_edu.viewer.legend import legend_html
from vompc_edu.viewer.readouts import LivePlots

__all__ = [
    "ACTIONS",
    "BUTTONS",
    "FIELDS",
    "VIEW_FIELDS",
    "WEIGHT_FIELDS",
    "Action",
    "Field",
    "build_gui",
    "mpc_changes",
    "solver_options",
]

WEIGHT_FIELDS = limits.WEIGHT_FIELDS
"""The cost weights the GUI edits."""
VIEW_FIELDS = (
    "all_robots",
    "show_robot_vo",
    "show_vo",
    "show_oca",
    "show_later",
    "show_unreachable",
    "show_horizons",
    "show_trails",
    "show_legend",
    "show_vspace",
)
"""The view checkboxes, each a `ViewOptions` flag of the same name."""
MPC_FIELDS = (
    "horizon",
    "tau",
    "backend",
    "solver",
    "time_limit",
    *(f"w_{w}" for w in WEIGHT_FIELDS),
)
"""The fields of the MPC settings, read together (`mpc_changes`)."""

BUTTONS = (
    ("play", "toggle_play"),
    ("step", "step"),
    ("reset", "reset"),
    ("live", "live"),
    ("add_obstacle", "add_obstacle"),
    ("remove_obstacle", "remove_obstacle"),
    ("export_toml", "export_toml"),
    ("export_log", "export_log"),
    ("export_gif", "export_gif"),
    ("fit_view", "fit_view"),
)
"""`(control, action)` of each button."""


def solver_options(backend: str) -> tuple[str, ...]:
    """`"auto"` first, then the solvers installed for `backend`, each once."""
    return ("auto", *(name for name in available_solvers(backend) if name != "auto"))


def build_gui(gui) -> SimpleNamespace:
    """Add the viewer's controls to `gui` (a server's or a page's); one attribute each."""
    g = SimpleNamespace()
    g.banner = gui.add_markdown("", visible=False)
    g.message = gui.add_markdown("", visible=False)
    with gui.add_folder("Run"):
        g.play = gui.add_button("Play", hint="Play or pause the closed loop")
        g.step = gui.add_button("Step", hint="One control period")
        g.reset = gui.add_button("Reset", hint="Back to t = 0 with the scenario as edited")
        g.speed = gui.add_slider("Speed [×]", min=0.25, max=20.0, step=0.25, initial_value=1.0)
        g.time = gui.add_slider("Step k", min=0, max=1, step=1, initial_value=0)
        g.live = gui.add_button("Back to live", hint="Show the end of the run again")
        g.status = gui.add_markdown("")
    with gui.add_folder("View"):
        g.robot = gui.add_dropdown("Robot", options=("-",))
        g.all_robots = gui.add_checkbox("Overlays of all robots", False)
        g.show_vo = gui.add_checkbox("VO cones", True)
        g.show_robot_vo = gui.add_checkbox("Robot-robot VOs", False)
        g.show_oca = gui.add_checkbox("OCA half-planes", True)
        g.show_later = gui.add_checkbox("Later horizon steps", True)
        g.show_unreachable = gui.add_checkbox(
            "Unreachable cones, idle rows",
            False,
            hint="Also cones that miss the speed circle and rows that allow all of it",
        )
        g.show_horizons = gui.add_checkbox("Predicted horizons", True)
        g.show_trails = gui.add_checkbox("Trails", True)
        g.scale = gui.add_number("Scale [m per m/s]", 4.0, step=0.5)
        g.show_vspace = gui.add_checkbox(
            "Velocity-space panel", True, hint="The selected robot's v_x, v_y plane"
        )
        g.show_legend = gui.add_checkbox("Legend", True)
        g.fit_view = gui.add_button("Fit view", hint="Frame robots, obstacles and path")
    with gui.add_folder("Legend") as g.legend_folder:
        g.legend = gui.add_html(legend_html())
    with gui.add_folder("Obstacles"):
        g.obstacle = gui.add_dropdown("Obstacle", options=("-",))
        g.obs_position = gui.add_vector2("Position [m]", (0.0, 0.0), step=0.1)
        g.obs_velocity = gui.add_vector2("Velocity [m/s]", (0.0, 0.0), step=0.05)
        g.obs_radius = gui.add_number("Radius [m]", 0.35, step=0.05)
        g.add_obstacle = gui.add_button("Add obstacle")
        g.remove_obstacle = gui.add_button("Remove obstacle")
    with gui.add_folder("MPC"):
        g.controller = gui.add_dropdown("Controller", options=CONTROLLER_KINDS)
        g.horizon = gui.add_number("Horizon N", 20, step=1)
        g.tau = gui.add_number("VO horizon tau [s]", 5.0, step=0.5)
        for w in WEIGHT_FIELDS:
            default = getattr(CostWeights(), w)
            setattr(g, f"w_{w}", gui.add_number(f"Weight {w}", float(default)))
        backends = tuple(b for b in BACKEND_NAMES if available_solvers(b))
        g.backend = gui.add_dropdown("Backend", options=backends or ("direct",))
        g.solver = gui.add_dropdown("Solver", options=("auto",))
        g.time_limit = gui.add_number(
            "Time limit [s]",
            0.0,
            min=0.0,
            step=0.01,
            hint="Wall-time limit of a solve, 0 for none: the viewer never waits longer",
        )
    with gui.add_folder("Scenario"):
        names = tuple(name for name, _ in list_scenarios())
        g.scenario = gui.add_dropdown("Scenario", options=names or ("-",))
        g.upload = gui.add_upload_button("Upload TOML", mime_type=".toml")
        g.export_toml = gui.add_button("Export scenario (.toml)")
        g.export_log = gui.add_button("Export run log (.npz)")
        g.export_gif = gui.add_button(
            "Export animation (.gif)", hint="The run so far, for a slide (a few seconds)"
        )
    with gui.add_folder("Readouts"):
        g.readout = gui.add_markdown("")
    g.plots = LivePlots(gui)
    return g


# ------------------------------------------------------------------------------ parsing
def _step(value, app) -> int:
    n_steps = app.sim.log.n_steps
    bad = (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or value != int(value)
        or not 0 <= value <= n_steps
    )
    if bad:
        raise limits.Refused(f"step must be an integer in 0..{n_steps}, got {value!r}")
    return int(value)


def _robot(value, app) -> int:
    names = [r.name for r in app.scenario.robots]
    if value not in names:
        raise limits.Refused(f"there is no robot {value!r}")
    return names.index(value)


def _obstacle(value, app) -> int | None:
    """The index of the chosen obstacle; `None` for the placeholder of an empty list."""
    names = app.obstacle_names
    if value in names:
        return names.index(value)
    if names or value != "-":
        raise limits.Refused(f"there is no obstacle {value!r}")
    return None


def _speed(value, _app) -> float:
    return limits.number("speed", value, positive=True)


def _scale(value, _app) -> float:
    return limits.number("scale", value, positive=True)


def _same(value, _app):
    return value


def mpc_changes(g, options) -> dict:
    """The MPC fields of the GUI `g` as changes of `MPCSettings` (`Scenario.with_mpc`).

    `options` are the solver options the `Solver` dropdown may hold. Raises `InputError`.
    """
    if g.backend.value not in g.backend.options:
        raise limits.Refused(f"backend {g.backend.value!r} is not installed")
    if g.solver.value not in options:
        raise limits.Refused(
            f"solver {g.solver.value!r} is not installed for the {g.backend.value} backend"
        )
    horizon = limits.number("horizon", g.horizon.value, positive=True)
    if horizon != int(horizon):
        raise limits.Refused("horizon", f"must be a positive integer, got {g.horizon.value!r}")
    limit = limits.number("time limit", g.time_limit.value, nonnegative=True)
    return {
        "horizon": int(horizon),
        "tau": limits.number("tau", g.tau.value, positive=True),
        "backend": str(g.backend.value),
        "solver": str(g.solver.value),
        "time_limit": limit if limit > 0 else None,
        "weights": {
            w: limits.number(f"weight {w}", getattr(g, f"w_{w}").value, nonnegative=True)
            for w in WEIGHT_FIELDS
        },
    }


# ------------------------------------------------------------------------------ the tables
@dataclass(frozen=True)
class Field:
    """What one GUI field does.

    `parse(value, app)` reads the field's value (it raises `InputError`, whose message the
    GUI shows), then the `ViewerApp` method `apply(key, parsed, client)` applies it. On a
    refusal the field shows `shown(app)` again, the value kept, or the method `restore()`
    puts the GUI back. A `view_only` field never changes the simulation, so it applies
    even while a late job holds it.
    """

    parse: Callable
    apply: str
    shown: Callable | None = None
    restore: str | None = None
    view_only: bool = False


def _view(key: str) -> Field:
    return Field(
        lambda value, _app: checks.flag(value, key),
        "_apply_view",
        shown=lambda app: bool(getattr(app.options, key)),
        view_only=True,
    )


def _shown_step(app) -> int:
    return app.sim.log.n_steps if app.view_step is None else app.view_step


FIELDS: dict[str, Field] = {
    "scenario": Field(_same, "_apply_scenario"),
    "controller": Field(_same, "_apply_controller"),
    **{key: Field(_same, "_apply_mpc") for key in ("backend", *MPC_FIELDS)},
    "speed": Field(_speed, "_apply_speed", shown=lambda app: app.speed, view_only=True),
    "time": Field(_step, "_apply_time", shown=_shown_step, view_only=True),
    "robot": Field(
        _robot,
        "_apply_robot",
        shown=lambda app: app.scenario.robots[app.options.selected].name,
        view_only=True,
    ),
    "obstacle": Field(
        _obstacle, "_apply_obstacle", restore="_sync_obstacle_options", view_only=True
    ),
    "obs_position": Field(_same, "_apply_obstacle_field"),
    "obs_velocity": Field(_same, "_apply_obstacle_field"),
    "obs_radius": Field(_same, "_apply_obstacle_field"),
    "scale": Field(_scale, "_apply_scale", shown=lambda app: app.options.scale, view_only=True),
    **{key: _view(key) for key in VIEW_FIELDS},
}
"""Every input field of the GUI, in the order one tick applies them."""


@dataclass(frozen=True)
class Action:
    """What one queued action does.

    The `ViewerApp` method `handler(action, args, client)` does it (returning `False` keeps
    it queued). A `view_only` action never changes the simulation (done even while a late
    job holds it); an `any_page` one is no edit (any page may ask for it).
    """

    handler: str
    view_only: bool = False
    any_page: bool = False


ACTIONS: dict[str, Action] = {
    "play": Action("_act_play", view_only=True),
    "pause": Action("_act_play", view_only=True),
    "toggle_play": Action("_act_play", view_only=True),
    "step": Action("_act_step"),
    "reset": Action("_act_reset"),
    "live": Action("_act_live", view_only=True),
    "scrub": Action("_act_scrub", view_only=True),
    "add_obstacle": Action("_act_add_obstacle"),
    "remove_obstacle": Action("_act_remove_obstacle"),
    "export_toml": Action("_act_export_toml", view_only=True, any_page=True),
    "export_log": Action("_act_export_log", view_only=True, any_page=True),
    "export_gif": Action("_act_export_gif", view_only=True, any_page=True),
    "fit_view": Action("_act_fit_view", view_only=True, any_page=True),
    "refused_drag": Action("_act_refused_drag", view_only=True, any_page=True),
    "upload": Action("_act_upload"),
    "load": Action("_act_load"),
}
"""Every action `ViewerApp.request` takes."""
