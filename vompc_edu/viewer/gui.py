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
from typing import TYPE_CHECKING

import numpy as np

from vompc_edu import checks
from vompc_edu.backends import available_solvers
from vompc_edu.controllers import CONTROLLER_KINDS
from vompc_edu.scenario import list_scenarios
from vompc_edu.settings import BACKEND_NAMES, CostWeights
from vompc_edu.viewer import limits
from vompc_edu.viewer.legend import legend_html
from vompc_edu.viewer.readouts import LivePlots

if TYPE_CHECKING:
    import threading

    from vompc_edu.scenario import Scenario
    from vompc_edu.settings import MPCSettings
    from vompc_edu.viewer.scene import Frame, ViewOptions

__all__ = [
    "ACTIONS",
    "BUTTONS",
    "FIELDS",
    "VIEW_FIELDS",
    "WEIGHT_FIELDS",
    "Action",
    "Field",
    "GuiState",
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


class GuiState:
    """Writing the app's state into the GUI: a part of `ViewerApp` (a base class of it).

    A value written here is no user edit: the field's callback, fired synchronously in
    the writing thread, is ignored (a thread-local flag), and the value is remembered as
    the one the app knows (`_known_values`).
    """

    if TYPE_CHECKING:
        # the state of `ViewerApp` this part reads and writes (set in `ViewerApp.__init__`
        # and `ViewerApp._load`), and the methods of its other parts that it calls
        gui: SimpleNamespace
        scenario: Scenario
        controller: str
        options: ViewOptions
        speed: float
        frame: Frame | None
        disabled_writes: int
        _local: threading.local
        _inbox_lock: threading.Lock
        _known_values: dict[int, object]
        _fields: dict[str, object]
        _obstacle_names: list[str]
        _selected_obstacle: int
        _editor_dirty: bool

        def _settings(self) -> MPCSettings: ...

    def _write(self, handle, **props) -> None:
        """Assign GUI properties without treating the change as a user edit."""
        self._local.writing = True
        try:
            for key, value in props.items():
                try:
                    if _same_value(getattr(handle, key), value):
                        continue
                except (AttributeError, TypeError, ValueError):
                    pass
                setattr(handle, key, value)
                if key == "disabled":
                    self.disabled_writes += 1
        finally:
            self._local.writing = False
            if "value" in props:
                self._known_values[id(handle)] = handle.value

    def _edited_since_known(self, handle) -> bool:
        """Whether a client has set `handle` since the app last wrote or applied it.

        viser stores a client's value before it calls the field's callback, so an edit can
        be in the handle and not yet queued; writing over it would lose it.
        """
        known = self._known_values.get(id(handle), handle.value)
        return not _same_value(handle.value, known, nan_equal=True)

    def _sync_gui_to_state(self) -> None:
        g = self.gui
        names = tuple(r.name for r in self.scenario.robots)
        self._write(g.robot, options=names)
        self._write(g.robot, value=names[self.options.selected])
        self._write(g.controller, value=self.controller)
        packaged = tuple(name for name, _ in list_scenarios())
        if self.scenario.name in packaged:
            self._write(g.scenario, options=packaged)
            self._write(g.scenario, value=self.scenario.name)
        else:
            label = f"{self.scenario.name} (uploaded)"
            self._write(g.scenario, options=(*packaged, label))
            self._write(g.scenario, value=label)
        self._sync_mpc_gui()
        self._sync_obstacle_options()
        self._sync_view_gui()

    def _sync_view_gui(self) -> None:
        """Show the view options, the speed and the selections as the session has them."""
        g = self.gui
        for key in VIEW_FIELDS:
            self._write(getattr(g, key), value=bool(getattr(self.options, key)))
        self._write(g.scale, value=float(self.options.scale))
        self._write(g.speed, value=float(self.speed))
        names = tuple(r.name for r in self.scenario.robots)
        self._write(g.robot, value=names[min(self.options.selected, len(names) - 1)])
        if self._obstacle_names:
            self._write(g.obstacle, value=self._obstacle_names[self._selected_obstacle])

    def _sync_mpc_gui(self) -> None:
        g, s = self.gui, self._settings()
        self._write(g.horizon, value=int(s.horizon))
        self._write(g.tau, value=float(s.tau))
        for w in WEIGHT_FIELDS:
            self._write(getattr(g, f"w_{w}"), value=float(getattr(s.weights, w)))
        if s.backend in g.backend.options:
            self._write(g.backend, value=s.backend)
        solvers = solver_options(s.backend)
        self._write(g.solver, options=solvers)
        self._write(g.solver, value=s.solver if s.solver in solvers else "auto")
        self._write(g.time_limit, value=float(s.time_limit or 0.0))

    def _sync_obstacle_options(self) -> None:
        g = self.gui
        names = tuple(self._obstacle_names) or ("-",)
        self._selected_obstacle = min(
            self._selected_obstacle, max(len(self._obstacle_names) - 1, 0)
        )
        self._write(g.obstacle, options=names)
        self._write(g.obstacle, value=names[self._selected_obstacle])
        has = bool(self._obstacle_names)
        for h in (g.obs_position, g.obs_velocity, g.obs_radius, g.remove_obstacle):
            self._write(h, disabled=not has)
        self._editor_dirty = True

    def _sync_obstacle_editor(self) -> None:
        """Show the selected obstacle of the drawn frame in the editor fields."""
        g = self.gui
        frame = self.frame
        j = self._selected_obstacle
        if frame is None or j >= frame.n_obstacles:
            return
        with self._inbox_lock:
            pending = set(self._fields)
        p = frame.obstacle_positions[j]
        v = frame.obstacle_velocities[j]
        shown = {
            "obs_position": (round(float(p[0]), 4), round(float(p[1]), 4)),
            "obs_velocity": (round(float(v[0]), 4), round(float(v[1]), 4)),
            "obs_radius": round(float(frame.obstacle_radii[j]), 4),
        }
        for key, value in shown.items():
            handle = getattr(g, key)
            # a client's edit, queued or still on its way to the queue, is newer than the frame
            if key not in pending and not self._edited_since_known(handle):
                self._write(handle, value=value)
        self._editor_dirty = False


def _same_value(a, b, nan_equal: bool = False) -> bool:
    """Whether two GUI values are equal; NaN equals NaN only with `nan_equal`.

    A write of a good value over a NaN must not be skipped; a NaN that is still the value
    the app knows is no new edit.
    """
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(
            _same_value(x, y, nan_equal) for x, y in zip(a, b, strict=True)
        )
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return nan_equal
    return type(a) is type(b) and a == b
