"""The interactive viewer: one `ViewerApp` per viser server, one session for every browser.

Threads. viser runs GUI callbacks in a thread pool (possibly out of order) and gizmo
callbacks on its event loop. Callbacks here only *record* what changed: the name of a GUI
field, a queued action (a button press, an upload), the latest pose of a dragged gizmo.
`ViewerApp.tick` is the one place that reads the recorded changes, validates them, edits
the `Simulation`, re-solves every robot's QP and draws, inside `server.atomic()`. The loop
thread of `run_viewer` calls `tick` at up to 60 Hz; tests call it directly.

Values are read from the GUI when `tick` runs, not from the callback's event, so the order
in which callbacks arrive does not matter. A value the viewer writes back to the GUI (a
refused edit restored, the time slider following the run) fires that field's callback
synchronously in the writing thread; a thread-local flag ignores those.

Editing happens at the live end of the run. With the time slider on an earlier step the
recorded run is shown read-only: edits there are refused with a message until the slider is
back at the end ("Back to live").

Time limit. With `MPCSettings.time_limit` set (the *Time limit* field), the work that an
edit or a play tick asks of the library (applying new settings, solving every robot's step,
loading a scenario) runs on a worker thread, and `tick` waits for it at most the limit.
A late job keeps the simulation to itself: the last result stays drawn, the readouts say
"solving… (late)", edits that would change the simulation wait in the inbox (the latest
of each kind wins), view changes still apply, and the result is applied by the first tick
after it arrives. Without a limit the same work runs in `tick` itself.

Several browsers share one session (in `shared` mode; `sessions.SessionHub` also serves a
presenter mode, where `may_edit` refuses the edits of watching pages, and a sandbox per
page). viser echoes a client's edit to every *other* client,
so two clients typing at once could each keep the other's value; after applying (or
refusing) an edit, the viewer sends the value it kept to every client, and after a drag it
sends the obstacle's pose to every client, so all of them end on the server's state.
"""

from __future__ import annotations

import bisect
import contextlib
import io
import math
import queue
import threading
import time
import warnings
from types import SimpleNamespace

import numpy as np

from vompc_edu.backends import UnknownSolverError, available_solvers, resolve_solver
from vompc_edu.metrics import closest_approach
from vompc_edu.mpc import Obstacles
from vompc_edu.scenario import (
    MAX_SPEED,
    ObstacleSpec,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
    scenario_from_toml,
)
from vompc_edu.settings import BACKEND_NAMES, CostWeights
from vompc_edu.sim import CONTROLLER_KINDS, SAMPLES_PER_PERIOD, SimLog, Simulation
from vompc_edu.viewer.drawing import RobotOverlay, overlay_from_result
from vompc_edu.viewer.framing import fit_camera, union_bounds
from vompc_edu.viewer.legend import legend_html
from vompc_edu.viewer.scene import Frame, ViewerScene, ViewOptions, robot_color
from vompc_edu.viewer.vspace import panel_placement

__all__ = ["ViewerApp"]

FRAME_PERIOD = 1.0 / 60.0
"""Target period of the loop while playing or dragging [s]."""
PLOT_PERIOD = 0.5
"""Wall time between live-plot updates while playing [s]."""
TRAIL_PERIOD = 0.2
"""Wall time between trail updates while playing [s]."""
TRAIL_STEPS = 400
"""Control steps of history drawn in a trail."""
PLOT_POINTS = 600
"""Most points sent per plot series."""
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
MAX_SPEED_GUI = 100.0
"""Largest obstacle speed component typed in the GUI [m/s]."""
MAX_RADIUS_GUI = 100.0
"""Largest obstacle radius typed in the GUI [m]."""
MAX_TAU_GUI = 1e3
"""Largest VO horizon `tau` the GUI accepts [s]."""
MAX_WEIGHT_GUI = 1e6
"""Largest cost weight the GUI accepts (the defaults lie between 0.05 and 1e4)."""
MAX_TIME_LIMIT_GUI = 60.0
"""Largest solver time limit the GUI accepts [s]."""
EXPORT_GIF_FRAMES = 80
"""Most frames of the animation the viewer exports (a long run is thinned evenly)."""
WORKER_IDLE = 2.0
"""Wall time after which an idle solve worker thread ends (a new job starts another) [s]."""

_WEIGHT_FIELDS = ("position", "velocity", "formation", "input", "slack")
_VIEW_FIELDS = (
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
_MPC_FIELDS = (
    "horizon",
    "tau",
    "backend",
    "solver",
    "time_limit",
    *(f"w_{w}" for w in _WEIGHT_FIELDS),
)
_FIELD_ORDER = (
    "scenario",
    "controller",
    "backend",
    *_MPC_FIELDS,
    "speed",
    "time",
    "robot",
    "obstacle",
    "obs_position",
    "obs_velocity",
    "obs_radius",
    "scale",
    *_VIEW_FIELDS,
)
_VIEW_ONLY_FIELDS = frozenset({"speed", "time", "robot", "obstacle", "scale", *_VIEW_FIELDS})
"""Fields that never touch the simulation: applied even while a late job holds it."""
_VIEW_ONLY_ACTIONS = frozenset(
    {
        "play",
        "pause",
        "toggle_play",
        "live",
        "scrub",
        "export_toml",
        "export_log",
        "export_gif",
        "fit_view",
        "refused_drag",
    }
)
"""Actions that never change the simulation: done even while a late job holds it."""
_NO_EDIT_ACTIONS = frozenset(
    {"export_toml", "export_log", "export_gif", "fit_view", "refused_drag"}
)
"""Actions any page may ask for, whoever may edit."""


WATCHER_REFUSAL = "this page watches: only the presenter edits"
"""What a page that may not edit is told when it tries."""


class Refused(ValueError):
    """An edit that the viewer did not apply; its message is shown in the GUI."""


def _number(
    name: str,
    value,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    maximum: float | None = None,
) -> float:
    """`value` as a finite float, or `Refused` naming `name` and the bound it breaks."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.floating, np.integer)
    ):
        raise Refused(f"{name} must be a number, got {value!r}")
    given, value = value, float(value)
    if not math.isfinite(value):
        raise Refused(f"{name} must be finite, got {given!r}")
    if positive and value <= 0:
        raise Refused(f"{name} must be positive, got {given!r}")
    if nonnegative and value < 0:
        raise Refused(f"{name} must not be negative, got {given!r}")
    if maximum is not None and abs(value) > maximum:
        bound = f"at most {maximum:g}" if positive or nonnegative else f"within ±{maximum:g}"
        raise Refused(f"{name} must be {bound}, got {given!r}")
    return value


def _vector(name: str, value, *, maximum: float) -> tuple[float, float]:
    """`value` as two finite floats within `maximum` in size, or `Refused`."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise Refused(f"{name} must be two numbers, got {value!r}")
    return (
        _number(f"{name}[0]", value[0], maximum=maximum),
        _number(f"{name}[1]", value[1], maximum=maximum),
    )


def _solver_options(backend: str) -> tuple[str, ...]:
    """`"auto"` first, then the solvers installed for `backend`, each once."""
    return ("auto", *(name for name in available_solvers(backend) if name != "auto"))


def _short(exc: BaseException, source: str | None = None) -> str:
    """One line of an exception's message, without a leading `source: `."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if source and text.startswith(f"{source}: "):
        text = text[len(source) + 2 :]
    return text


class _Job:
    """One piece of library work (`fn()`), run on the worker thread or inline.

    `kind` is `"solve"` (apply pending settings, solve every robot's step) or `"load"`
    (build and solve the first step of another scenario); `serial` is the app's edit
    counter when the job was made, so a result computed for an older state is dropped.
    """

    def __init__(self, kind: str, fn, *, serial: int, sim, label: str = "", on_done=None):
        self.kind = kind
        self.fn = fn
        self.serial = serial
        self.sim = sim
        self.label = label
        self.on_done = on_done
        self.settings = None
        """MPC settings the job applies before solving (`None`: the simulation's)."""
        self.done = threading.Event()
        self.value = None
        self.error: BaseException | None = None
        self.started = time.perf_counter()
        self.elapsed = 0.0
        """Wall time the job took [s] (set when done)."""

    def run(self) -> None:
        """Call `fn`, keep its value or exception, then set `done`."""
        self.started = time.perf_counter()
        try:
            self.value = self.fn()
        except BaseException as exc:  # handed to the tick that collects the job
            self.error = exc
        finally:
            self.elapsed = time.perf_counter() - self.started
            self.done.set()


class _Worker:
    """A daemon thread that runs submitted `_Job`s in order; it ends after idling.

    `wake` is set after each job so the viewer loop collects the result at once.
    """

    def __init__(self, wake: threading.Event) -> None:
        self._wake = wake
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue[_Job] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    @property
    def alive(self) -> bool:
        """Whether a worker thread runs now."""
        with self._lock:
            return self._thread is not None

    def submit(self, job: _Job) -> None:
        """Queue `job`, starting a thread if none runs."""
        with self._lock:
            self._jobs.put(job)
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="vompc-viewer-solve", daemon=True
                )
                self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                job = self._jobs.get(timeout=WORKER_IDLE)
            except queue.Empty:
                with self._lock:
                    if self._jobs.empty():
                        self._thread = None
                        return
                continue
            job.run()
            self._wake.set()


class ViewerApp:
    """The viewer's state, GUI and scene on one viser server.

    Parameters
    ----------
    server
        A `viser.ViserServer` (see `vompc_edu.viewer.make_server` for safe defaults).
    scenario
        A `vompc_edu.scenario.Scenario` or the name or path of one.
    controller
        One of `vompc_edu.sim.CONTROLLER_KINDS`.
    simulation
        An already built `Simulation` of `scenario` (skips building a second one).
    may_edit
        `may_edit(client) -> bool`: whether an edit from `client` is applied (default: every
        client's is). A refused edit changes nothing and every page is sent the kept value;
        the camera, Fit view and the exports are no edits. Calls from Python
        (`client=None`) are always applied.
    wake
        The event set by every callback (a loop serving several apps passes one for all).
    """

    def __init__(
        self,
        server,
        scenario: Scenario | str = "paper_obstacles",
        controller: str = "vompc",
        *,
        simulation: Simulation | None = None,
        may_edit=None,
        wake: threading.Event | None = None,
    ) -> None:
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        if controller not in CONTROLLER_KINDS:
            raise ValueError(
                f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}"
            )
        self.server = server
        self.wake = threading.Event() if wake is None else wake
        """Set by every callback so the loop thread ticks at once."""
        self.may_edit = may_edit
        self.refused_edits = 0
        """Edits refused because their client may not edit (see `may_edit`)."""
        self.closed = False
        """Set by `close`: the session is let go and `tick` does nothing."""
        self.disabled_writes = 0
        """Times a control was disabled or enabled for every page (a per-page lock is then
        sent again)."""
        self._state_lock = threading.RLock()
        self._inbox_lock = threading.Lock()
        self._fields: dict[str, object] = {}
        self._actions: list[tuple] = []
        self._drags: dict[int, tuple[float, float]] = {}
        self._local = threading.local()
        self._known_values: dict[int, object] = {}
        """`id(handle)` -> the value the app last wrote to or applied from that GUI field."""
        self.options = ViewOptions()
        self.message = ""
        """The last refusal or error shown to the user ("" when none)."""
        self.playing = False
        self.speed = 1.0
        self.last_solve_time = 0.0
        """Wall time of the last re-solve of every robot [s]."""
        self.last_render_time = 0.0
        """Wall time of the last scene update [s]."""
        self.frame: Frame | None = None
        """The frame drawn last."""
        self.last_download: tuple[str, bytes] | None = None
        """Name and content of the last file offered for download."""
        self._selected_obstacle = 0
        self._view_k: int | None = None
        self._accum = 0.0
        self._last_tick: float | None = None
        self._last_plot = -math.inf
        self._last_trail = -math.inf
        self._plots_dirty = True
        self._editor_dirty = True
        self._serial = 0
        """Counts changes of the simulation's state; a job made at an older count is stale."""
        self._job: _Job | None = None
        """The library work outstanding (at most one), or `None`."""
        self._late = False
        self._pending_settings = None
        """Settings accepted in the GUI, applied by the next solve job."""
        self._tick_start = time.perf_counter()
        self._worker = _Worker(self.wake)
        # a flat top-down view needs no image-based lighting; without it a browser that
        # renders WebGL in software (no GPU) draws the first frame in about a second
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(True, cast_shadow=False)
        self._scene = ViewerScene(server)
        self._scene.obstacle_gizmo_callback = self._on_gizmo
        self._build_gui()
        sim, results, self.last_solve_time = self._prepare(scenario, controller, simulation)
        self._load(scenario, controller, sim, results)
        server.on_client_connect(self._on_client_connect)
        self.tick()

    # =================================================================== public API
    def show_banner(self, text: str) -> None:
        """Show `text` at the top of the GUI panel ("" hides it)."""
        self._write(self.gui.banner, content=f"**{text}**" if text else "", visible=bool(text))

    def close(self) -> None:
        """Let go of the session (its page has left): no more ticks, handles dropped."""
        with self._state_lock:
            self.playing = False
            self.closed = True
            self._scene.nodes.nodes.clear()
            self._scene.last_drawn = {}

    @property
    def scene(self) -> ViewerScene:
        """The drawn scene (node registry and last drawn geometry)."""
        return self._scene

    @property
    def node_count(self) -> int:
        """Number of scene nodes created so far (never shrinks, grows only to a high mark)."""
        return len(self._scene.nodes)

    @property
    def lock(self) -> threading.RLock:
        """Held by `tick`: hold it to read a consistent state from another thread."""
        return self._state_lock

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Names of the obstacles now, in the order of `sim.obstacles`."""
        return tuple(self._obstacle_names)

    @property
    def selected_obstacle(self) -> int:
        """Index of the obstacle shown in the editor fields."""
        return self._selected_obstacle

    @property
    def late(self) -> bool:
        """Whether a solve (or a scenario load) is outstanding past the time limit."""
        return self._job is not None and self._late

    @property
    def busy(self) -> bool:
        """Whether library work is outstanding on the worker thread."""
        return self._job is not None

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Tick until no library work is outstanding; whether that happened in `timeout` [s]."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._state_lock:
                job = self._job
            if job is None:
                return True
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            job.done.wait(left)
            self.tick()

    @property
    def view_step(self) -> int | None:
        """Step shown by the time slider, or `None` at the live end of the run."""
        return self._view_k

    def move_obstacle(self, j: int, position) -> None:
        """Move obstacle `j` to `position` [m]: what dragging its gizmo does.

        The move is checked by the next `tick` like any edit (a non-finite or far position
        is refused there); `position` must be two numbers.
        """
        try:
            xy = np.asarray(position, dtype=float).reshape(2)
        except (TypeError, ValueError):
            raise ValueError(f"position must be two numbers [m], got {position!r}") from None
        with self._inbox_lock:
            self._drags[int(j)] = (float(xy[0]), float(xy[1]))
        self.wake.set()

    def request(self, action: str, *args, client=None) -> None:
        """Queue an action for the next `tick`, as a button does.

        Actions: `"play"`, `"pause"`, `"toggle_play"`, `"step"`, `"reset"`, `"live"`,
        `"scrub", k`, `"add_obstacle"`, `"remove_obstacle"`, `"export_toml"`,
        `"export_log"`, `"upload", name, content`, `"load", scenario_name`.
        """
        with self._inbox_lock:
            self._actions.append((action, args, client))
        self.wake.set()

    def tick(self, now: float | None = None) -> bool:
        """Apply pending edits, advance when playing, re-solve if needed, draw. Never raises.

        Returns whether the scene was redrawn.
        """
        now = time.perf_counter() if now is None else float(now)
        with self._state_lock:
            if self.closed:
                return False
            try:
                return self._tick(now)
            except Exception as exc:  # the server keeps running whatever happens
                self.playing = False
                self._show_message(f"error: {_short(exc)}")
                self._write(self.gui.play, label="Play")
                return False

    def export_scenario_toml(self) -> str:
        """The scenario as edited, as TOML (see `edited_scenario`)."""
        with self._state_lock:
            return self.edited_scenario().to_toml()

    def export_log_npz(self) -> bytes:
        """The run log as `.npz` bytes (`SimLog.load` reads it back)."""
        with self._state_lock:
            buffer = io.BytesIO()
            _uniform_log(self.sim.log).save(buffer)
            return buffer.getvalue()

    def export_animation_gif(self, max_frames: int = EXPORT_GIF_FRAMES) -> bytes:
        """The run so far as an animated GIF (`vompc_edu.plots.animate_run`), as bytes."""
        import tempfile
        from pathlib import Path

        from vompc_edu.plots import animate_run

        with self._state_lock, tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.gif"
            animate_run(_uniform_log(self.sim.log), path, max_frames=max_frames, dpi=64)
            return path.read_bytes()

    def edited_scenario(self) -> Scenario:
        r"""The loaded scenario with the current settings and obstacles.

        An obstacle edited at time $t$ at position $p(t)$ with velocity $v$ is written with
        the start position $p(0) = p(t) - v\,t$, so the exported scenario replays the edit.
        """
        sim = self.sim
        obs = sim.obstacles
        t = sim.t
        specs = [
            ObstacleSpec(
                name=self._obstacle_names[j],
                position=obs.positions[j] - t * obs.velocities[j],
                velocity=obs.velocities[j],
                radius=float(obs.radii[j]),
            )
            for j in range(len(obs))
        ]
        return self.scenario.replace(mpc=self._settings(), obstacles=tuple(specs))

    # ====================================================================== GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        g = SimpleNamespace()
        self.gui = g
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
            for w in _WEIGHT_FIELDS:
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
        self._plots_folder = gui.add_folder("Live plots", expand_by_default=False)
        self._plot_names: tuple[str, ...] | None = None
        g.plots = {}
        for key in _FIELD_ORDER:
            handle = getattr(g, key)
            handle.on_update(lambda event, _key=key: self._on_field(_key, event))
        for key, action in (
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
        ):
            getattr(g, key).on_click(lambda event, _a=action: self.request(_a, client=event.client))
        g.upload.on_upload(self._on_upload)

    def _make_plots(self) -> None:
        """One uPlot per quantity, one series per robot (re-made when the team changes)."""
        import viser.uplot as uplot

        g = self.gui
        names = tuple(r.name for r in self.scenario.robots)
        if names == self._plot_names:
            self._plots_dirty = True
            return
        self._plot_names = names
        for handle in g.plots.values():
            handle.remove()
        g.plots = {}
        n = self.sim.n_robots
        x = np.zeros(2)
        with self._plots_folder:
            for key, title in (
                ("tracking", "tracking error |p - (p_r + d)| [m]"),
                ("clearance", "clearance to the nearest obstacle or robot [m]"),
                ("input", "largest input component |tau| [N]"),
            ):
                series = [uplot.Series(label="t [s]")]
                for i in range(n):
                    r, gg, b = robot_color(i)
                    series.append(
                        uplot.Series(
                            label=self.scenario.robots[i].name,
                            stroke=f"rgb({r},{gg},{b})",
                            width=1.5,
                        )
                    )
                g.plots[key] = self.server.gui.add_uplot(
                    data=tuple([x] + [np.zeros(2)] * n),
                    series=tuple(series),
                    title=title,
                    scales={"x": uplot.Scale(time=False)},
                    axes=(uplot.Axis(label="t [s]"), uplot.Axis()),
                    aspect=1.8,
                )
        self._plots_dirty = True

    # ------------------------------------------------------------------ callbacks
    def _on_field(self, key: str, event) -> None:
        if getattr(self._local, "writing", False):
            return
        with self._inbox_lock:
            self._fields[key] = getattr(event, "client", None)
        self.wake.set()

    def _on_upload(self, event) -> None:
        upload = event.target.value
        name = getattr(upload, "name", None)
        content = getattr(upload, "content", None)
        if not isinstance(content, (bytes, bytearray, memoryview)):
            content = b""
        self.request("upload", str(name or "<upload>"), bytes(content), client=event.client)

    def _on_gizmo(self, j: int, event) -> None:
        phase = getattr(event, "phase", "update")
        if not self._allowed(getattr(event, "client", None)):
            if phase == "end":  # the gizmo goes back for every page
                self._scene.set_dragging(j, False)
                self.request("refused_drag", client=event.client)
            return
        pos = np.asarray(event.target.position, dtype=float)
        with self._inbox_lock:
            self._drags[j] = (float(pos[0]), float(pos[1]))
            self._scene.set_dragging(j, phase != "end")
        self.wake.set()

    def _on_client_connect(self, client) -> None:
        position, look_at = self.camera_pose(client)
        if client.client_id not in self.server.get_clients():
            return  # gone again before its camera could be set (a tab opened and closed)
        with warnings.catch_warnings():
            # it may still leave between the check and the message: viser then drops it
            warnings.filterwarnings("ignore", "Queued a .* on a closed connection")
            client.camera.position = position
            client.camera.look_at = look_at

    def camera_pose(
        self, client=None, bounds: tuple[float, float, float, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Top-down camera `(position, look_at)` [m] fitting `bounds` beside the GUI panel.

        `bounds` `(xmin, ymin, xmax, ymax)` defaults to `scenario_bounds`; the page size and
        field of view are the client's when it has reported its camera (see
        `vompc_edu.viewer.framing.fit_camera`: the GUI panel and the toasts stay clear).
        """
        bounds = self.scenario_bounds() if bounds is None else bounds
        width_px, height_px, fov = 1280.0, 800.0, 75.0 * math.pi / 180
        if client is not None:
            # a camera not reported yet raises AssertionError in viser
            with contextlib.suppress(AssertionError, AttributeError, TypeError, ValueError):
                cam = client.camera
                if cam.image_width and cam.image_height:
                    width_px, height_px = float(cam.image_width), float(cam.image_height)
                fov = float(cam.fov)
        return fit_camera(bounds, width_px, height_px, fov)

    def world_bounds(self, margin: float = 1.0, now: bool = False):
        """`(xmin, ymin, xmax, ymax)` [m] of the robots, the obstacles and the leader's path.

        The robots' and obstacles' start, or with `now` their positions in the drawn frame.
        """
        sc = self.scenario
        frame = self.frame if now else None
        if frame is not None:
            pts = [frame.positions, frame.obstacle_positions]
        else:
            pts = [np.array([r.position for r in sc.robots], dtype=float)]
            if sc.obstacles:
                pts.append(np.array([o.position for o in sc.obstacles], dtype=float))
        pts.append(np.asarray(self._leader_path, dtype=float))
        allp = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts])
        allp = allp[np.all(np.isfinite(allp), axis=1)]
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def scenario_bounds(self, margin: float = 1.0, now: bool = False):
        """`world_bounds` and, when shown, the velocity-space panel beside them [m]."""
        panel = self._scene.vspace.bounds() if self.options.show_vspace else None
        return union_bounds(self.world_bounds(margin, now), panel)

    def fit_view(self, client=None) -> None:
        """Frame the robots and obstacles now, the leader's path and the panel.

        For `client` (its own camera), or for every connected client.
        """
        bounds = self.scenario_bounds(now=True)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            position, look_at = self.camera_pose(c, bounds)
            with warnings.catch_warnings(), contextlib.suppress(Exception):
                warnings.filterwarnings("ignore", "Queued a .* on a closed connection")
                c.camera.position = position
                c.camera.look_at = look_at

    # ------------------------------------------------------------- GUI writing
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

    def _show_message(self, text: str) -> None:
        self.message = text
        g = self.gui
        if text:
            self._write(g.message, content=f"**{text}**", visible=True)
        else:
            self._write(g.message, visible=False)

    def _allowed(self, client) -> bool:
        """Whether an edit from `client` is applied (see `may_edit`)."""
        return client is None or self.may_edit is None or bool(self.may_edit(client))

    def _refuse_field(self, key: str, client) -> None:
        """Put back the value a refused client typed into `key`, on every page."""
        handle = getattr(self.gui, key)
        known = self._known_values.get(id(handle), handle.value)
        self._write(handle, value=known)
        _resend_value(handle)
        self._refuse_watcher(client)
        self._dirty = True

    def _refuse_watcher(self, client) -> None:
        """Tell `client` (only) that its edit was refused: it may watch, not edit."""
        self.refused_edits += 1
        with contextlib.suppress(Exception):  # a closed connection must not stop the loop
            client.add_notification("Refused", WATCHER_REFUSAL, auto_close_seconds=6.0, color="red")

    def _refuse(self, text: str, client=None) -> None:
        self._show_message(f"Refused: {text}")
        if client is not None:
            # a closed connection must not stop the loop
            with contextlib.suppress(Exception):
                client.add_notification("Refused", text, auto_close_seconds=6.0, color="red")

    # ===================================================================== loading
    def _prepare(self, scenario: Scenario, controller: str, simulation=None):
        """A `Simulation` of `scenario`, its first solved step and the solve's wall time [s].

        Raises `Refused` (one line) for a scenario beyond the viewer's limits or one whose
        simulation cannot be built or solved.
        """
        _check_viewer_limits(scenario)
        try:
            sim = simulation if simulation is not None else Simulation(scenario, controller)
            t0 = time.perf_counter()
            results = sim.solve()
            elapsed = time.perf_counter() - t0
        except Exception as exc:  # whatever the library raises, the session goes on
            raise Refused(f"{scenario.name} with {controller}: {_short(exc)}") from exc
        return sim, results, elapsed

    def _switch(self, scenario: Scenario, controller: str, client, message: str = "") -> None:
        """Load `scenario` with `controller` if its first step solves; refuse otherwise.

        The simulation is built and solved by a `"load"` job (on the worker when a time limit
        is set): until it is done the current session stays drawn, and a refusal restores
        the GUI to it.
        """

        def done(job: _Job) -> None:
            if isinstance(job.error, Refused):
                self._refuse(str(job.error), client)
                self._sync_gui_to_state()
                return
            if job.error is not None:
                raise job.error
            sim, results, elapsed = job.value
            self.last_solve_time = elapsed
            self._load(scenario, controller, sim, results)
            self._show_message(message)

        self._run_job(
            _Job(
                "load",
                lambda: self._prepare(scenario, controller),
                serial=self._serial,
                sim=self.sim,
                label=f"loading {scenario.name}",
                on_done=done,
            )
        )

    def _load(self, scenario: Scenario, controller: str, sim: Simulation, results) -> None:
        self.sim = sim
        self.scenario = scenario
        self.controller = controller
        self._serial += 1
        self._pending_settings = None
        self._obstacle_names = [o.name for o in scenario.obstacles]
        self._names_at: list[tuple[str, ...]] = [tuple(self._obstacle_names)]
        self._history: list[list[RobotOverlay]] = []
        self._log_serial = getattr(self, "_log_serial", 0) + 1
        self._trail_key: tuple | None = None
        self._tracks: dict[str, dict] = {}
        self._series = _Series(sim.n_robots)
        self._collided: set[tuple[str, int, str]] = set()
        self._collision_counts: list[int] = [0]
        self._view_k = None
        self.playing = False
        self._write(self.gui.play, label="Play")
        self._accum = 0.0
        self._selected_obstacle = 0
        self.options.selected = min(self.options.selected, sim.n_robots - 1)
        self._leader_times = np.arange(0.0, scenario.duration + 1e-9, 0.25)
        self._leader_path = np.asarray(scenario.leader.position(self._leader_times), dtype=float)
        self._links = sorted(
            {
                tuple(sorted((i, j)))
                for i in range(sim.n_robots)
                for j in sim.formation.neighbours(i)
            }
        )
        self._scene.vspace.place(*panel_placement(self.world_bounds()))
        position, look_at = self.camera_pose()
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at
        self._set_results(results)
        self._sync_gui_to_state()
        self._make_plots()
        names = tuple(r.name for r in scenario.robots)
        self._write(self.gui.legend, content=legend_html(names, vspace=True))
        self._dirty = True
        self._editor_dirty = True
        self._scene._grid_extent = None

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
        for key in _VIEW_FIELDS:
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
        for w in _WEIGHT_FIELDS:
            self._write(getattr(g, f"w_{w}"), value=float(getattr(s.weights, w)))
        if s.backend in g.backend.options:
            self._write(g.backend, value=s.backend)
        solvers = _solver_options(s.backend)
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

    # ================================================================= library work
    def _settings(self):
        """The MPC settings in force: accepted in the GUI, being applied, or the simulation's."""
        if self._pending_settings is not None:
            return self._pending_settings
        job = self._job
        if job is not None and job.settings is not None:
            return job.settings
        return self.sim.settings

    def _deadline(self) -> float | None:
        """`perf_counter` time by which this tick stops waiting for library work, or `None`."""
        limit = self._settings().time_limit
        return None if limit is None else self._tick_start + float(limit)

    def _run_job(self, job: _Job) -> bool:
        """Run `job` (inline without a time limit, else on the worker); whether it is done.

        With a time limit the tick waits for the job until its deadline (the tick's start
        plus the limit of the settings in force, including those the job applies); a job
        still running then is collected by a later tick.
        """
        self._job = job
        deadline = self._deadline()
        if deadline is None:
            job.run()
        else:
            self._worker.submit(job)
            job.done.wait(max(0.0, deadline - time.perf_counter()))
        if self._collect():
            return True
        if not self._late:
            self._late = True
            self._dirty = True
        return False

    def _collect(self) -> bool:
        """Apply the outstanding job if it is done; whether none is outstanding now."""
        job = self._job
        if job is None:
            return True
        if not job.done.is_set():
            return False
        self._job = None
        self._late = False
        self._dirty = True
        if job.kind == "load":
            job.on_done(job)
            return True
        if isinstance(job.error, Refused):
            self._refuse(str(job.error))
            self._sync_mpc_gui()
            self._needs_solve = True
            return True
        if job.error is not None:
            raise job.error
        if job.sim is self.sim and job.serial == self._serial:
            self.last_solve_time = job.elapsed
            self._set_results(job.value)
        return True

    def _solve_current(self) -> bool:
        """Solve every robot's step at the current time; whether the results are current."""
        if not self._collect():
            return False
        if not self._needs_solve:
            return True
        sim, old, new = self.sim, self.sim.settings, self._pending_settings
        self._pending_settings = None

        def work():
            if new is not None and new != sim.settings:
                try:
                    sim.set_settings(new)
                except Exception as exc:
                    with contextlib.suppress(Exception):  # restoring must not raise here
                        sim.set_settings(old)
                    raise Refused(_short(exc, self.scenario.source)) from exc
            return sim.solve()

        job = _Job("solve", work, serial=self._serial, sim=sim, label="solving")
        job.settings = new
        self._run_job(job)
        return not self._needs_solve

    def _set_results(self, results) -> None:
        self.results = results
        self._current = [overlay_from_result(r, self.sim.model) for r in results]
        self._needs_solve = False
        self._dirty = True
        self._plots_dirty = True

    # ====================================================================== tick
    def _tick(self, now: float) -> bool:
        self._tick_start = time.perf_counter()
        self._collect()
        with self._inbox_lock:
            actions, self._actions = self._actions, []
            fields_, self._fields = self._fields, {}
            drags, self._drags = self._drags, {}
        held_actions: list[tuple] = []
        for idx, (action, args, client) in enumerate(actions):
            if self._job is not None and action not in _VIEW_ONLY_ACTIONS:
                held_actions = actions[idx:]
                break
            if not self._do_action(action, args, client):
                held_actions = actions[idx:]
                break
        held_fields: dict[str, object] = {}
        for key in _FIELD_ORDER:
            if key not in fields_:
                continue
            if self._job is not None and key not in _VIEW_ONLY_FIELDS:
                held_fields[key] = fields_[key]
                continue
            if self._allowed(fields_[key]):
                self._apply_field(key, fields_[key])
            else:
                self._refuse_field(key, fields_[key])
        held_drags: dict[int, tuple[float, float]] = {}
        for j, xy in drags.items():
            if self._job is not None:
                held_drags[j] = xy
            else:
                self._edit_obstacle(j, position=xy, from_gizmo=True)
        if held_actions or held_fields or held_drags:
            # kept for the tick after the late job; newer edits of the same field win
            with self._inbox_lock:
                self._actions = held_actions + self._actions
                self._fields = {**held_fields, **self._fields}
                self._drags = {**held_drags, **self._drags}
        if self._scene.pose_resend_pending:
            self._dirty = True
        if self.playing:
            self._advance(now)
        self._last_tick = now
        if self._needs_solve and self._view_k is None:
            self._solve_current()
        drew = False
        if self._dirty:
            self.render(now)
            drew = True
        if self._plots_dirty and now - self._last_plot >= PLOT_PERIOD:
            self._update_plots()
            self._last_plot = now
        return drew

    def _advance(self, now: float) -> None:
        last = self._last_tick if self._last_tick is not None else now
        self._accum += min(max(now - last, 0.0), 0.25) * self.speed
        dt = self.sim.dt
        if self._accum < dt:
            return
        if self._job is None and self._step_once():
            self._accum -= dt
        self._accum = min(self._accum, dt)  # never queue up more than one period

    def _step_once(self) -> bool:
        """Advance one period (or one recorded step); whether it happened.

        It does not happen while library work is outstanding: the step needs the current
        step's results, and the simulation belongs to the job.
        """
        if self._view_k is not None:
            # playing back the recording
            self._view_k += 1
            if self._view_k >= self.sim.log.n_steps:
                self._view_k = None
            self._dirty = True
            self._plots_dirty = True
            self._editor_dirty = True
            return True
        if self._job is not None or (self._needs_solve and not self._solve_current()):
            return False
        sim = self.sim
        before = sim.obstacles
        t_before = sim.t
        sim.make_step(self.results)
        self._serial += 1
        self._history.append(self._current)
        self._names_at.append(tuple(self._obstacle_names))
        self._record_collisions(before)
        self._series.record_step(sim, sim.log.n_steps - 1)
        self._needs_solve = True
        self._dirty = True
        self._plots_dirty = True
        self._editor_dirty = True
        end = self.scenario.duration
        if self.playing and t_before < end - 1e-9 <= sim.t:
            self.playing = False
            self._write(self.gui.play, label="Play")
            self._show_message(f"End of the scenario ({end:g} s): Play continues the run.")
        return True

    # ------------------------------------------------------------------ actions
    def _do_action(self, action: str, args: tuple, client) -> bool:
        """Do one queued action; `False` when it must wait for a late job (kept queued)."""
        g = self.gui
        if action not in _NO_EDIT_ACTIONS and not self._allowed(client):
            self._refuse_watcher(client)
            return True
        if action in ("play", "toggle_play", "pause"):
            play = (not self.playing) if action == "toggle_play" else action == "play"
            self.playing = play
            self._accum = 0.0
            self._write(g.play, label="Pause" if play else "Play")
            if play and self.message.startswith("End of the scenario"):
                self._show_message("")
            self._dirty = True
        elif action == "step":
            self.playing = False
            self._write(g.play, label="Play")
            return self._step_once()
        elif action == "reset":
            self._reset(client)
        elif action == "live":
            self._scrub(None)
        elif action == "scrub":
            k = args[0] if args else None
            if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
                self._refuse(f"step must be an integer, got {k!r}", client)
                self._dirty = True
            else:
                self._scrub(int(k))
        elif action == "add_obstacle":
            self._add_obstacle(client)
        elif action == "remove_obstacle":
            self._remove_obstacle(client)
        elif action == "export_toml":
            name = f"{self.scenario.name}_edited.toml"
            self._offer(name, self.edited_scenario().to_toml().encode(), client)
        elif action == "export_log":
            buffer = io.BytesIO()
            try:
                _uniform_log(self.sim.log).save(buffer)
            except ValueError as exc:
                self._refuse(f"cannot export the log: {_short(exc)}", client)
                return True
            self._offer(
                f"{self.scenario.name}_{self.controller}_log.npz", buffer.getvalue(), client
            )
        elif action == "export_gif":
            try:
                content = self.export_animation_gif()
            except ValueError as exc:
                self._refuse(f"cannot export the animation: {_short(exc)}", client)
                return True
            self._offer(f"{self.scenario.name}_{self.controller}.gif", content, client)
        elif action == "fit_view":
            self.fit_view(client)
        elif action == "refused_drag":
            self._refuse_watcher(client)
            self._dirty = True
        elif action == "upload":
            self._upload(args[0], args[1], client)
        elif action == "load":
            self._load_named(str(args[0]), client)
        else:
            raise ValueError(f"unknown action {action!r}")
        return True

    def _offer(self, name: str, content: bytes, client) -> None:
        self.last_download = (name, content)
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)

    def _reset(self, client=None) -> None:
        try:
            edited = self.edited_scenario()
        except ValueError as exc:
            self._refuse(f"cannot reset: {_short(exc)}", client)
            return
        self._switch(edited, self.controller, client)

    def _scrub(self, k: int | None) -> None:
        n_steps = self.sim.log.n_steps
        if k is None or k >= n_steps:
            self._view_k = None
        else:
            self._view_k = max(int(k), 0)
        self._dirty = True
        self._plots_dirty = True
        self._editor_dirty = True
        if self._view_k is None and self.message.startswith("Refused: the recorded run"):
            self._show_message("")

    def _read_only(self, client) -> bool:
        if self._view_k is None:
            return False
        self._refuse(
            f"the recorded run is read-only (showing step {self._view_k}); press "
            "'Back to live' or move the time slider to the end to edit",
            client,
        )
        self._editor_dirty = True
        self._dirty = True
        return True

    def _upload(self, name: str, content: bytes, client) -> None:
        try:
            scenario = scenario_from_toml(content, name or "<upload>")
            _check_viewer_limits(scenario)
        except (Refused, ScenarioError, ValueError) as exc:
            self._refuse(_short(exc), client)
            return
        self._switch(scenario, self.controller, client)

    def _load_named(self, name: str, client) -> None:
        if name.endswith("(uploaded)"):
            if name != f"{self.scenario.name} (uploaded)":
                self._refuse(f"no uploaded scenario {name!r}", client)
                self._sync_gui_to_state()
            return
        try:
            scenario = load_scenario(name)
        except (ScenarioError, ValueError) as exc:
            self._refuse(_short(exc), client)
            self._sync_gui_to_state()
            return
        self._switch(scenario, self.controller, client)

    # ------------------------------------------------------------------- fields
    def _apply_field(self, key: str, client) -> None:
        """Apply the GUI field `key`; a refused value is replaced by the last good one.

        Either way the value kept is sent to every browser (viser echoes an edit only to
        the clients other than its sender, so two senders could otherwise disagree).
        """
        handle = getattr(self.gui, key)
        try:
            self._apply_field_value(key, client)
        finally:
            self._known_values[id(handle)] = handle.value
            if client is not None:
                _resend_value(handle)

    def _apply_field_value(self, key: str, client) -> None:
        g = self.gui
        if key == "speed":
            try:
                self.speed = _number(
                    "speed", g.speed.value, positive=True, maximum=MAX_SPEED_FACTOR
                )
                self._dirty = True
            except Refused as exc:
                self._refuse(str(exc), client)
                self._write(g.speed, value=self.speed)
        elif key == "time":
            value = g.time.value
            n_steps = self.sim.log.n_steps
            bad = (
                isinstance(value, (bool, np.bool_))
                or not isinstance(value, (int, float, np.integer, np.floating))
                or not math.isfinite(value)
                or value != int(value)
                or not 0 <= value <= n_steps
            )
            if bad:
                self._refuse(f"step must be an integer in 0..{n_steps}, got {value!r}", client)
                self._dirty = True
                shown = n_steps if self._view_k is None else self._view_k
                self._write(g.time, value=shown)
                return
            self._scrub(int(value))
        elif key == "robot":
            names = [r.name for r in self.scenario.robots]
            if g.robot.value in names:
                self.options.selected = names.index(g.robot.value)
                self._dirty = True
            else:
                self._refuse(f"there is no robot {g.robot.value!r}", client)
                self._write(g.robot, value=names[self.options.selected])
        elif key == "obstacle":
            if g.obstacle.value in self._obstacle_names:
                self._selected_obstacle = self._obstacle_names.index(g.obstacle.value)
                self._editor_dirty = True
                self._dirty = True
            elif self._obstacle_names or g.obstacle.value != "-":
                self._refuse(f"there is no obstacle {g.obstacle.value!r}", client)
                self._sync_obstacle_options()
        elif key in ("obs_position", "obs_velocity", "obs_radius"):
            j = self._selected_obstacle
            value = getattr(g, key).value
            kw = {key[4:]: value}
            self._edit_obstacle(j, client=client, **kw)
        elif key == "scale":
            try:
                self.options.scale = _number("scale", g.scale.value, positive=True, maximum=100.0)
                self._dirty = True
            except Refused as exc:
                self._refuse(str(exc), client)
                self._write(g.scale, value=self.options.scale)
        elif key in _VIEW_FIELDS:
            value = getattr(g, key).value
            if isinstance(value, (bool, np.bool_)):
                setattr(self.options, key, bool(value))
                self._dirty = True
            else:
                self._refuse(f"{key} must be true or false, got {value!r}", client)
                self._write(getattr(g, key), value=bool(getattr(self.options, key)))
        elif key in _MPC_FIELDS:
            self._edit_settings(key, client)
        elif key == "controller":
            self._change_controller(g.controller.value, client)
        elif key == "scenario" and g.scenario.value != self.scenario.name:
            self._load_named(str(g.scenario.value), client)

    def _edit_obstacle(
        self,
        j: int,
        *,
        position=None,
        velocity=None,
        radius=None,
        client=None,
        from_gizmo: bool = False,
    ) -> bool:
        sim = self.sim
        obs = sim.obstacles
        if self._read_only(client):
            return False
        if not 0 <= j < len(obs):
            self._refuse(f"there is no obstacle {j}", client)
            self._editor_dirty = True
            self._dirty = True
            return False
        name = self._obstacle_names[j]
        try:
            # the viewer's own bounds first, then the scenario's checks of the whole obstacle
            if position is not None:
                position = _vector("position", position, maximum=MAX_COORDINATE_GUI)
            if velocity is not None:
                velocity = _vector("velocity", velocity, maximum=min(MAX_SPEED_GUI, MAX_SPEED))
            if radius is not None:
                radius = _number("radius", radius, positive=True, maximum=MAX_RADIUS_GUI)
            p = obs.positions[j] if position is None else position
            v = obs.velocities[j] if velocity is None else velocity
            r = obs.radii[j] if radius is None else radius
            spec = ObstacleSpec(name=name, position=p, velocity=v, radius=r)
        except (Refused, ValueError, TypeError) as exc:
            self._refuse(f"{name}: {_short(exc)}", client)
            self._editor_dirty = True
            self._dirty = True
            return False
        positions = obs.positions.copy()
        velocities = obs.velocities.copy()
        radii = obs.radii.copy()
        positions[j], velocities[j], radii[j] = spec.position, spec.velocity, spec.radius
        if (
            np.array_equal(positions, obs.positions)
            and np.array_equal(velocities, obs.velocities)
            and np.array_equal(radii, obs.radii)
        ):
            return True
        sim.set_obstacles(Obstacles(positions, velocities, radii))
        self._serial += 1
        self._needs_solve = True
        self._dirty = True
        if not from_gizmo or j == self._selected_obstacle:
            self._editor_dirty = True
        if self.message.startswith("Refused"):
            self._show_message("")
        return True

    def _add_obstacle(self, client) -> None:
        if self._read_only(client):
            return
        sim = self.sim
        obs = sim.obstacles
        if len(obs) >= MAX_OBSTACLES_GUI:
            self._refuse(f"at most {MAX_OBSTACLES_GUI} obstacles", client)
            return
        i = self.options.selected
        p_robot = sim.model.position(sim.states[i])
        v_robot = sim.model.world_velocity(sim.states[i])
        speed = float(np.hypot(*v_robot))
        ahead = v_robot / speed if speed > 1e-3 else np.array([1.0, 0.0])
        position = np.clip(p_robot + 3.0 * ahead, -MAX_COORDINATE_GUI, MAX_COORDINATE_GUI)
        k = len(self._obstacle_names) + 1
        while f"obstacle{k}" in self._obstacle_names:
            k += 1
        name = f"obstacle{k}"
        self._obstacle_names.append(name)
        sim.set_obstacles(
            Obstacles(
                np.vstack([obs.positions, position[None]]),
                np.vstack([obs.velocities, np.zeros((1, 2))]),
                np.concatenate([obs.radii, [0.35]]),
            )
        )
        self._serial += 1
        self._names_at[-1] = tuple(self._obstacle_names)
        self._selected_obstacle = len(self._obstacle_names) - 1
        self._sync_obstacle_options()
        self._needs_solve = True
        self._dirty = True

    def _remove_obstacle(self, client) -> None:
        if self._read_only(client):
            return
        sim = self.sim
        obs = sim.obstacles
        j = self._selected_obstacle
        if not 0 <= j < len(obs):
            self._refuse("there is no obstacle to remove", client)
            return
        keep = np.arange(len(obs)) != j
        del self._obstacle_names[j]
        sim.set_obstacles(Obstacles(obs.positions[keep], obs.velocities[keep], obs.radii[keep]))
        self._serial += 1
        self._names_at[-1] = tuple(self._obstacle_names)
        self._selected_obstacle = max(0, min(j, len(self._obstacle_names) - 1))
        self._sync_obstacle_options()
        self._needs_solve = True
        self._dirty = True

    def _edit_settings(self, key: str, client) -> None:
        """Check the MPC fields; accepted settings are applied by the next solve job."""
        g, sim = self.gui, self.sim
        old = self._settings()
        if key == "backend" and g.backend.value in g.backend.options:
            solvers = _solver_options(str(g.backend.value))
            self._write(g.solver, options=solvers)
            if g.solver.value not in solvers:
                self._write(g.solver, value="auto")
        try:
            if g.backend.value not in g.backend.options:
                raise Refused(f"backend {g.backend.value!r} is not installed")
            if g.solver.value not in g.solver.options:
                raise Refused(
                    f"solver {g.solver.value!r} is not installed for the {g.backend.value} backend"
                )
            horizon = _number("horizon", g.horizon.value, positive=True, maximum=MAX_HORIZON_GUI)
            if horizon != int(horizon):
                raise Refused(f"horizon must be a positive integer, got {g.horizon.value!r}")
            limit = _number(
                "time limit", g.time_limit.value, nonnegative=True, maximum=MAX_TIME_LIMIT_GUI
            )
            changes = {
                "horizon": int(horizon),
                "tau": _number("tau", g.tau.value, positive=True, maximum=MAX_TAU_GUI),
                "backend": str(g.backend.value),
                "solver": str(g.solver.value),
                "time_limit": limit if limit > 0 else None,
                "weights": {
                    w: _number(
                        f"weight {w}",
                        getattr(g, f"w_{w}").value,
                        nonnegative=True,
                        maximum=MAX_WEIGHT_GUI,
                    )
                    for w in _WEIGHT_FIELDS
                },
            }
            new = self.scenario.replace(mpc=old).with_mpc(**changes).mpc
            if new == old:
                self._sync_mpc_gui()  # e.g. 0.0 written back as the time limit's "none"
                return
            if sim.kind != "orca":
                resolve_solver(new.backend, new.solver, sim.controllers[0].structure)
        except (Refused, ScenarioError, UnknownSolverError, ValueError, TypeError) as exc:
            self._refuse(_short(exc, self.scenario.source), client)
            self._sync_mpc_gui()
            return
        self._pending_settings = new
        self._serial += 1
        self._needs_solve = True
        self._dirty = True
        if self.message.startswith("Refused"):
            self._show_message("")

    def _change_controller(self, kind, client) -> None:
        if kind == self.controller:
            return
        if kind not in CONTROLLER_KINDS:
            self._refuse(
                f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}", client
            )
            self._write(self.gui.controller, value=self.controller)
            return
        try:
            edited = self.edited_scenario()
        except ValueError as exc:
            self._refuse(_short(exc), client)
            self._write(self.gui.controller, value=self.controller)
            return
        self._switch(edited, kind, client, f"Controller {kind}: the run restarted at t = 0.")

    # ================================================================== drawing
    def current_frame(self) -> Frame:
        """The frame to draw: the live step, or the recorded step of the time slider."""
        sim = self.sim
        rec = sim.log.records
        model = sim.model
        live = self._view_k is None
        k = sim.log.n_steps if live else self._view_k
        states = np.asarray(rec["states"][k], dtype=float)
        if live:
            predictions = np.stack([np.asarray(r.states)[:, :2] for r in self.results])
            overlays: list[RobotOverlay | None] = list(self._current)
            obstacle_names = tuple(self._obstacle_names)
        else:
            predictions = np.asarray(rec["predictions"][k], dtype=float)[:, :, :2]
            overlays = list(self._history[k])
            obstacle_names = self._names_at[k]
        positions = np.asarray(rec["obstacle_positions"][k], dtype=float).reshape(-1, 2)
        present = np.all(np.isfinite(positions), axis=1)
        vel = np.asarray(rec["obstacle_velocities"][k], dtype=float).reshape(-1, 2)
        radii = np.asarray(rec["obstacle_radii"][k], dtype=float).reshape(-1)
        m = min(len(obstacle_names), int(np.count_nonzero(present)))
        robot_trails, obstacle_trails = self._trails(k, obstacle_names[:m])
        return Frame(
            step=k,
            t=float(rec["times"][k]),
            live=live,
            names=tuple(r.name for r in self.scenario.robots),
            positions=model.position(states),
            headings=np.asarray(model.heading(states), dtype=float).reshape(-1),
            velocities=model.world_velocity(states),
            radii=sim.radii,
            safety_radii=sim.safety_radii,
            predictions=predictions,
            slots=np.asarray(rec["slots"][k], dtype=float),
            leader=np.asarray(rec["leader"][k], dtype=float),
            links=self._links,
            obstacle_names=tuple(obstacle_names[:m]),
            obstacle_positions=positions[:m],
            obstacle_velocities=vel[:m],
            obstacle_radii=radii[:m],
            overlays=overlays,
            tau=float(sim.settings.tau),
            vmax=float(sim.model.max_speed()),
            leader_path=self._leader_path,
            robot_trails=robot_trails,
            obstacle_trails=obstacle_trails,
            preferred_velocities=self._preferred_velocities(float(rec["times"][k])),
        )

    def _preferred_velocities(self, t: float) -> np.ndarray:
        """`(n, 2)` the tracking cost's reference velocity [m/s] at `t + dt`.

        Every slot moves with the leader (eq. 14's references), so each robot's preferred
        velocity is the leader's velocity at the step the first rows constrain.
        """
        v = np.asarray(self.scenario.leader.velocity(np.array([t + self.sim.dt])), dtype=float)
        return np.repeat(v.reshape(-1, 2)[:1], self.sim.n_robots, axis=0)

    def _trails(self, k: int, names: tuple[str, ...]):
        """Robot samples up to step `k`; obstacle positions per step, NaN where broken.

        The steps before `k` never change once recorded and are cached; the obstacles'
        positions at `k` itself follow edits and are appended fresh.
        """
        rec = self.sim.log.records
        key = (self._log_serial, k, names)
        if self._trail_key != key:
            first = max(0, k - TRAIL_STEPS)
            samples = rec["sample_positions"][
                first * SAMPLES_PER_PERIOD : k * SAMPLES_PER_PERIOD + 1
            ]
            robot = np.asarray(samples, dtype=float).reshape(-1, self.sim.n_robots, 2)
            history = [self._obstacle_track(name, first, k) for name in names]
            self._trail_key, self._trail_value = key, (robot, history)
        robot, history = self._trail_value
        at = self._names_at[k] if k < len(self._names_at) else tuple(self._obstacle_names)
        obstacle = []
        for name, (pts, last) in zip(names, history, strict=True):
            if name not in at:
                obstacle.append(pts)
                continue
            j = at.index(name)
            p = np.asarray(rec["obstacle_positions"][k][j], dtype=float)
            tail = [p] if self._continues(last, p) else [np.full(2, np.nan), p]
            obstacle.append(np.vstack([pts, *tail]) if len(pts) else np.array(tail))
        return robot, obstacle

    def _obstacle_track(self, name: str, first: int, k: int):
        """Positions of obstacle `name` at steps `first..k-1` and its last `(p, v)`.

        A NaN row breaks the track where the obstacle was absent or moved by an edit (and
        before its first point). Recorded steps never change, so the track is kept per
        obstacle and extended by the steps recorded since (while playing, one per step)
        instead of walked again over the whole trail.
        """
        rec = self.sim.log.records
        track = self._tracks.get(name)
        if (
            track is None
            or track["serial"] != self._log_serial
            or not (track["first"] <= first and track["upto"] <= k)
        ):
            track = {"serial": self._log_serial, "first": first, "upto": first, "last": None}
            track["steps"], track["points"] = [], []
            self._tracks[name] = track
        steps, points, last = track["steps"], track["points"], track["last"]
        for step in range(track["upto"], k):
            at = self._names_at[step]
            if name not in at:
                last = None
                continue
            j = at.index(name)
            p = np.asarray(rec["obstacle_positions"][step][j], dtype=float)
            v = np.asarray(rec["obstacle_velocities"][step][j], dtype=float)
            if not self._continues(last, p):
                steps.append(step)
                points.append(np.full(2, np.nan))
            steps.append(step)
            points.append(p)
            last = (p, v)
        track["upto"], track["last"] = k, last
        drop = bisect.bisect_left(steps, first)
        if drop:
            del steps[:drop], points[:drop]
            track["first"] = first
        pts = points if not points or np.isnan(points[0][0]) else [np.full(2, np.nan), *points]
        return np.array(pts).reshape(-1, 2), last

    def _continues(self, last, p: np.ndarray) -> bool:
        """Whether `p` follows `last = (p, v)` by one period of motion (else: an edit)."""
        if last is None:
            return False
        p0, v0 = last
        return bool(np.hypot(*(p - p0)) <= 1.5 * np.hypot(*v0) * self.sim.dt + 1e-6)

    def render(self, now: float | None = None) -> None:
        """Draw the current frame and the readouts (inside `server.atomic()`)."""
        now = time.perf_counter() if now is None else now
        t0 = time.perf_counter()
        frame = self.current_frame()
        self.frame = frame
        self.options.update_trails = not self.playing or now - self._last_trail >= TRAIL_PERIOD
        if self.options.update_trails:
            self._last_trail = now
        with self._inbox_lock:
            hold = set(self._drags)  # moves waiting for a late job: the browser has them
        with self.server.atomic():
            self._scene.draw(frame, self.options, hold=hold)
            self._update_gui(frame)
        self._dirty = False
        self.last_render_time = time.perf_counter() - t0

    def _update_gui(self, frame: Frame) -> None:
        g = self.gui
        n_steps = self.sim.log.n_steps
        self._write(g.time, max=max(n_steps, 1))
        self._write(g.time, value=frame.step)
        mode = "live" if frame.live else "recorded, read-only"
        state = f"playing ×{self.speed:g}" if self.playing else "paused"
        if self.late:
            state += f" · {self._job.label}… (late)"
        self._write(
            g.status,
            content=(
                f"t = {frame.t:.1f} s · step {frame.step} of {n_steps} · {state} · {mode}  \n"
                f"VO horizon tau = {frame.tau:g} s · scale: 1 m/s drawn as "
                f"{self.options.scale:g} m"
            ),
        )
        self._write(g.live, disabled=frame.live)
        self._write(g.legend_folder, visible=self.options.show_legend)
        self._write(g.readout, content=self._readout(frame))
        if self._editor_dirty:
            self._sync_obstacle_editor()

    def _readout(self, frame: Frame) -> str:
        rows = []
        if self.late:
            limit = self._settings().time_limit
            rows += [
                f"**{self._job.label}… (late)**: over the time limit of {limit:g} s; "
                "the last result is drawn until the new one arrives, and edits wait.",
                "",
            ]
        rows += [
            "| robot | status | solver | fallback | solve [ms] | slack now / horizon [m/s] "
            "| clearance [m] |",
            "|---|---|---|---|---|---|---|",
        ]
        clearance = _clearances(frame)
        for i, ov in enumerate(frame.overlays):
            if ov is None:
                continue
            fb = ov.fallback if ov.fallback == "none" else f"**{ov.fallback}**"
            status = ov.status if ov.status == "solved" else f"**{ov.status}**"
            rows.append(
                f"| {frame.names[i]} | {status} | {ov.solver or '-'} | {fb} | "
                f"{1e3 * ov.solve_time:.2f} | {ov.slack_first:.3g} / {ov.slack:.3g} | "
                f"{clearance[i]:.2f} |"
            )
        k = frame.step
        n_coll = self._collision_counts[min(k, len(self._collision_counts) - 1)]
        past = self._series.arrays(k)["clearance"]
        closest = float(np.min(np.append(past.reshape(-1), clearance))) if frame.n_robots else 0.0
        rows.append("")
        rows.append(
            f"collisions so far: **{n_coll}** pairs · smallest clearance so far "
            f"{closest:.2f} m  \n"
            f"re-solve {1e3 * self.last_solve_time:.1f} ms · draw "
            f"{1e3 * self.last_render_time:.1f} ms"
        )
        return "\n".join(rows)

    def _update_plots(self) -> None:
        g = self.gui
        frame = self.frame
        if not g.plots or frame is None:
            return
        data = self._series.arrays(frame.step)
        live_input = (
            np.array([np.max(np.abs(r.input)) for r in self.results])
            if frame.live
            else self._series.input_at(frame.step)
        )
        times = np.append(data["t"], frame.t)
        values = {
            "tracking": np.vstack(
                [data["tracking"], np.linalg.norm(frame.positions - frame.slots, axis=1)]
            ),
            "clearance": np.vstack([data["clearance"], _clearances(frame)]),
            "input": np.vstack([data["input"], live_input]),
        }
        step = max(1, math.ceil(times.size / PLOT_POINTS))
        idx = np.unique(np.append(np.arange(0, times.size, step), times.size - 1))
        for key, y in values.items():
            if times.size < 2:
                x = np.array([times[0], times[0] + 1e-3])
                series = [
                    np.repeat(np.nan_to_num(y[-1, i], posinf=0.0), 2) for i in range(y.shape[1])
                ]
            else:
                x = times[idx]
                series = [np.nan_to_num(y[idx, i], nan=0.0, posinf=0.0) for i in range(y.shape[1])]
            g.plots[key].data = tuple([x, *series])
        self._plots_dirty = False

    def _record_collisions(self, before: Obstacles) -> None:
        """Add the pairs in contact during the last period (as `compute_metrics` counts).

        In contact at one of its samples or between two of them, the sample that starts
        the period included.
        """
        rec = self.sim.log.records
        S = SAMPLES_PER_PERIOD
        samples = np.asarray(rec["sample_positions"][-S - 1 :], dtype=float)
        frac = (np.arange(0, S + 1) / S)[:, None, None]
        obs = before.positions[None] + frac * self.sim.dt * before.velocities[None]
        radii = self.sim.radii
        names = self._names_at[-2] if len(self._names_at) >= 2 else tuple(self._obstacle_names)
        if len(before):
            rel = samples[:, :, None, :] - obs[:, None, :, :]
            d = closest_approach(rel[:-1], rel[1:])
            hit = (d < radii[None, :, None] + before.radii[None, None, :]).any(axis=0)
            for i, j in zip(*np.nonzero(hit), strict=True):
                label = names[j] if j < len(names) else str(j)
                self._collided.add(("obstacle", int(i), label))
        n = self.sim.n_robots
        if n > 1:
            rel = samples[:, :, None, :] - samples[:, None, :, :]
            d = closest_approach(rel[:-1], rel[1:])
            hit = (d < (radii[:, None] + radii[None, :])[None]).any(axis=0)
            for i, j in zip(*np.nonzero(np.triu(hit, 1)), strict=True):
                self._collided.add(("robot", int(i), str(int(j))))
        self._collision_counts.append(len(self._collided))


class _Series:
    """Per-step values for the live plots: state `k` and the input applied at step `k`."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.t: list[float] = []
        self.tracking: list[np.ndarray] = []
        self.clearance: list[np.ndarray] = []
        self.input: list[np.ndarray] = []

    def record_step(self, sim: Simulation, k: int) -> None:
        """Append the values of step `k` (its state and the input applied there)."""
        rec = sim.log.records
        states = np.asarray(rec["states"][k], dtype=float)
        pos = sim.model.position(states)
        slots = np.asarray(rec["slots"][k], dtype=float)
        self.t.append(float(rec["times"][k]))
        self.tracking.append(np.linalg.norm(pos - slots, axis=1))
        ob = np.asarray(rec["obstacle_positions"][k], dtype=float).reshape(-1, 2)
        rad = np.asarray(rec["obstacle_radii"][k], dtype=float).reshape(-1)
        self.clearance.append(_clearance_values(pos, sim.radii, ob, rad))
        self.input.append(np.max(np.abs(np.asarray(rec["inputs"][k], dtype=float)), axis=1))

    def input_at(self, k: int) -> np.ndarray:
        """Largest input component of each robot at step `k` [N]."""
        return self.input[k] if k < len(self.input) else np.zeros(self.n)

    def arrays(self, upto: int) -> dict[str, np.ndarray]:
        """Steps `0..upto-1` as arrays `(k,)` and `(k, n)`."""
        upto = min(upto, len(self.t))
        empty = np.zeros((0, self.n))
        if upto == 0:
            return {"t": np.zeros(0), "tracking": empty, "clearance": empty, "input": empty}
        return {
            "t": np.asarray(self.t[:upto]),
            "tracking": np.asarray(self.tracking[:upto]),
            "clearance": np.asarray(self.clearance[:upto]),
            "input": np.asarray(self.input[:upto]),
        }


def _clearance_values(pos, radii, ob_pos, ob_radii) -> np.ndarray:
    """Distance to the nearest obstacle or other robot minus both body radii [m], `(n,)`."""
    n = pos.shape[0]
    out = np.full(n, np.inf)
    ok = np.all(np.isfinite(ob_pos), axis=1)
    if np.any(ok):
        d = np.linalg.norm(pos[:, None, :] - ob_pos[None, ok], axis=2)
        out = np.minimum(out, np.min(d - radii[:, None] - ob_radii[None, ok], axis=1))
    if n > 1:
        d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2) - (
            radii[:, None] + radii[None, :]
        )
        d[np.arange(n), np.arange(n)] = np.inf
        out = np.minimum(out, d.min(axis=1))
    return out


def _clearances(frame: Frame) -> np.ndarray:
    return _clearance_values(
        frame.positions, frame.radii, frame.obstacle_positions, frame.obstacle_radii
    )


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


def _uniform_log(log: SimLog) -> SimLog:
    """`log`, or a copy padded with NaN to one horizon when the horizon changed mid-run.

    `SimLog.arrays` stacks the per-step predictions and half-planes, which needs one horizon
    length; after a change of `N` in the viewer the shorter steps are padded.
    """
    rec = log.records
    preds = rec["predictions"]
    if not preds:
        return log
    lengths = {np.shape(p)[1] for p in preds}
    slots = {np.shape(a) for a in rec["halfplane_normals"]}
    if len(lengths) <= 1 and len(slots) <= 1:
        return log
    out = SimLog(meta=dict(log.meta))
    for key, values in rec.items():
        out.records[key] = list(values)
    n_pred = max(lengths)

    def pad_axis(a: np.ndarray, axis: int, size: int) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if a.shape[axis] >= size:
            return a
        widths = [(0, 0)] * a.ndim
        widths[axis] = (0, size - a.shape[axis])
        return np.pad(a, widths, constant_values=np.nan)

    out.records["predictions"] = [pad_axis(p, 1, n_pred) for p in preds]
    normals = rec["halfplane_normals"]
    offsets = rec["halfplane_offsets"]
    shape_max = np.max([np.shape(a) for a in normals], axis=0)
    out.records["halfplane_normals"] = [
        _pad_to(np.asarray(a, dtype=float), tuple(shape_max)) for a in normals
    ]
    out.records["halfplane_offsets"] = [
        _pad_to(np.asarray(a, dtype=float), tuple(shape_max[:-1])) for a in offsets
    ]
    return out


def _pad_to(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    out = np.full(shape, np.nan)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out


def _check_viewer_limits(scenario: Scenario) -> None:
    """Refuse a scenario beyond what the viewer runs interactively (see the `MAX_*_GUI`)."""
    s = scenario.mpc
    checks = (
        (len(scenario.robots) <= MAX_ROBOTS_GUI, f"at most {MAX_ROBOTS_GUI} robots"),
        (len(scenario.obstacles) <= MAX_OBSTACLES_GUI, f"at most {MAX_OBSTACLES_GUI} obstacles"),
        (s.horizon <= MAX_HORIZON_GUI, f"a horizon of at most {MAX_HORIZON_GUI}"),
        (s.tau <= MAX_TAU_GUI, f"a VO horizon tau of at most {MAX_TAU_GUI:g} s"),
        (
            s.time_limit is None or s.time_limit <= MAX_TIME_LIMIT_GUI,
            f"a time limit of at most {MAX_TIME_LIMIT_GUI:g} s",
        ),
        (
            all(getattr(s.weights, w) <= MAX_WEIGHT_GUI for w in _WEIGHT_FIELDS),
            f"cost weights of at most {MAX_WEIGHT_GUI:g}",
        ),
    )
    for ok, text in checks:
        if not ok:
            raise Refused(f"{scenario.name}: the viewer runs scenarios with {text}")


def _resend_value(handle) -> None:
    """Send `handle`'s value to every client, the one that sent it included.

    viser's GUI handles skip an assignment of the value they already hold, so the update
    message is queued directly (a viser without these internals leaves it to viser's echo).
    """
    with contextlib.suppress(AttributeError, ImportError, TypeError):
        from viser._messages import GuiUpdateMessage

        impl = handle._impl
        message = GuiUpdateMessage(impl.uuid, {"value": impl.value})
        impl.gui_api._websock_interface.queue_message(message)
