"""The interactive viewer: one `ViewerApp` per viser server, one session for every browser.

Threads. viser runs GUI callbacks in a thread pool (possibly out of order) and gizmo
callbacks on its event loop. Callbacks here only *record* what changed: the name of a GUI
field, a queued action (a button press, an upload), the latest pose of a dragged gizmo.
`ViewerApp.tick` is the one place that reads the recorded changes, validates them, edits
the `Simulation`, re-solves every robot's QP and draws, inside `server.atomic()`. The loop
thread (`vompc_edu.viewer.loop.ViewerLoop`) calls `tick` at up to 60 Hz; tests call it
directly.

Values are read from the GUI when `tick` runs, not from the callback's event, so the order
in which callbacks arrive does not matter. A value the viewer writes back to the GUI (a
refused edit restored, the time slider following the run) fires that field's callback
synchronously in the writing thread; a thread-local flag ignores those. What each field
and each action does is a table of `vompc_edu.viewer.gui` (`FIELDS`, `ACTIONS`).

Editing happens at the live end of the run. With the time slider on an earlier step the
recorded run is shown read-only: edits there are refused with a message until the slider is
back at the end ("Back to live").

Time limit. With `MPCSettings.time_limit` set (the *Time limit* field), the work that an
edit or a play tick asks of the library (applying new settings, solving every robot's step,
loading a scenario) runs on a worker thread (`vompc_edu.viewer.jobs`), and `tick` waits for
it at most the limit. A late job keeps the simulation to itself: the last result stays
drawn, the readouts say "solving… (late)", edits that would change the simulation wait in
the inbox (the latest of each kind wins), view changes still apply, and the result is
applied by the first tick after it arrives. Without a limit the same work runs in `tick`.

Redrawing. Every change that needs a redraw counts one edit (`_changed`); `tick` draws when
the count differs from the count of the last drawing.

Several browsers share one session (in `shared` mode; `sessions.SessionHub` also serves a
presenter mode, where `may_edit` refuses the edits of watching pages, and a sandbox per
page). viser echoes a client's edit to every *other* client, so two clients typing at once
could each keep the other's value; after applying (or refusing) an edit, the viewer sends
the value it kept to every client, and after a drag it sends the obstacle's pose to every
client, so all of them end on the server's state.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np

from vompc_edu.checks import InputError
from vompc_edu.controllers import check_kind
from vompc_edu.scenario import Scenario, load_scenario
from vompc_edu.settings import MPCSettings
from vompc_edu.sim import Simulation
from vompc_edu.viewer import _viser_compat as compat
from vompc_edu.viewer.actions import EXPORT_GIF_FRAMES, Actions
from vompc_edu.viewer.camera import camera_pose, place_camera, world_bounds
from vompc_edu.viewer.drawing import overlay_from_result
from vompc_edu.viewer.edits import FieldEdits
from vompc_edu.viewer.framing import union_bounds
from vompc_edu.viewer.gui import ACTIONS, BUTTONS, FIELDS, GuiState, build_gui
from vompc_edu.viewer.history import History
from vompc_edu.viewer.jobs import FirstStep, Job, JobRunner, first_step, short
from vompc_edu.viewer.legend import legend_html
from vompc_edu.viewer.limits import Refused
from vompc_edu.viewer.readouts import PLOT_PERIOD, readout, status
from vompc_edu.viewer.scene import Frame, ViewerScene, ViewOptions
from vompc_edu.viewer.vspace import panel_placement

__all__ = ["EXPORT_GIF_FRAMES", "TRAIL_PERIOD", "WATCHER_REFUSAL", "Refused", "ViewerApp"]

TRAIL_PERIOD = 0.2
"""Wall time between trail updates while playing [s]."""
WATCHER_REFUSAL = "this page watches: only the presenter edits"
"""What a page that may not edit is told when it tries."""


class ViewerApp(GuiState, FieldEdits, Actions):
    """The viewer's state, GUI and scene on one viser server.

    Parameters
    ----------
    server
        A `viser.ViserServer` (see `vompc_edu.viewer.make_server` for safe defaults).
    scenario
        A `vompc_edu.scenario.Scenario` or the name or path of one.
    controller
        One of `vompc_edu.controllers.CONTROLLER_KINDS`.
    simulation
        An already built `Simulation` of `scenario` (skips building a second one).
    first
        The first step of `scenario` already built and solved (`jobs.first_step`): the
        session starts from it instead of solving again.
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
        first: FirstStep | None = None,
        may_edit=None,
        wake: threading.Event | None = None,
    ) -> None:
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        check_kind(controller)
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
        self._last_trail = -math.inf
        self._editor_dirty = True
        self._edits = 0
        """Counts the changes that need a redraw (`_changed`)."""
        self._drawn = -1
        """`_edits` when the scene was last drawn."""
        self._serial = 0
        """Counts changes of the simulation's state; a job made at an older count is stale."""
        self._job: Job | None = None
        """The library work outstanding (at most one), or `None`."""
        self._late = False
        self._pending_settings = None
        """Settings accepted in the GUI, applied by the next solve job."""
        self._tick_start = time.perf_counter()
        self._jobs = JobRunner(self.wake)
        # a flat top-down view needs no image-based lighting; without it a browser that
        # renders WebGL in software (no GPU) draws the first frame in about a second
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(True, cast_shadow=False)
        self._scene = ViewerScene(server)
        self._scene.obstacle_gizmo_callback = self._on_gizmo
        self.gui = build_gui(server.gui)
        for key in FIELDS:
            getattr(self.gui, key).on_update(lambda event, _key=key: self._on_field(_key, event))
        for key, action in BUTTONS:
            getattr(self.gui, key).on_click(
                lambda event, _a=action: self.request(_a, client=event.client)
            )
        self.gui.upload.on_upload(self._on_upload)
        if first is None:
            first = first_step(scenario, controller, simulation)
        self.last_solve_time = first.elapsed
        self._load(scenario, controller, first.sim, first.results)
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
        self._jobs.shutdown()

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

    @property
    def dirty(self) -> bool:
        """Whether something changed since the scene was last drawn."""
        return self._edits != self._drawn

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
            job.wait(left)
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

        Actions (`vompc_edu.viewer.gui.ACTIONS`): `"play"`, `"pause"`, `"toggle_play"`,
        `"step"`, `"reset"`, `"live"`, `"scrub", k`, `"add_obstacle"`, `"remove_obstacle"`,
        `"export_toml"`, `"export_log"`, `"export_gif"`, `"fit_view"`,
        `"upload", name, content`, `"load", scenario_name`.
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
                self._show_message(f"error: {short(exc)}")
                self._write(self.gui.play, label="Play")
                return False

    # =================================================================== camera
    def camera_pose(
        self, client=None, bounds: tuple[float, float, float, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Top-down camera `(position, look_at)` [m] fitting `bounds` beside the GUI panel.

        `bounds` `(xmin, ymin, xmax, ymax)` defaults to `scenario_bounds`; the page size and
        field of view are the client's when it has reported its camera (see
        `vompc_edu.viewer.camera.camera_pose`: the GUI panel and the toasts stay clear).
        """
        return camera_pose(client, self.scenario_bounds() if bounds is None else bounds)

    def world_bounds(self, margin: float = 1.0, now: bool = False):
        """`(xmin, ymin, xmax, ymax)` [m] of the robots, the obstacles and the leader's path.

        The robots' and obstacles' start, or with `now` their positions in the drawn frame.
        """
        frame = self.frame if now else None
        return world_bounds(self.scenario, self.history.leader_path, frame, margin)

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
            with contextlib.suppress(Exception):  # a page that left must not stop the loop
                place_camera(c, *self.camera_pose(c, bounds))

    def _on_client_connect(self, client) -> None:
        position, look_at = self.camera_pose(client)
        if client.client_id not in self.server.get_clients():
            return  # gone again before its camera could be set (a tab opened and closed)
        place_camera(client, position, look_at)

    # ================================================================ callbacks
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

    # ============================================================ GUI writing
    def _changed(self) -> None:
        """Something drawn changed: the next tick draws."""
        self._edits += 1

    def _show_message(self, text: str) -> None:
        self.message = text
        if text:
            self._write(self.gui.message, content=f"**{text}**", visible=True)
        else:
            self._write(self.gui.message, visible=False)

    def _clear_refusal(self) -> None:
        if self.message.startswith("Refused"):
            self._show_message("")

    def _allowed(self, client) -> bool:
        """Whether an edit from `client` is applied (see `may_edit`)."""
        return client is None or self.may_edit is None or bool(self.may_edit(client))

    def _refuse_field(self, key: str, client) -> None:
        """Put back the value a refused client typed into `key`, on every page."""
        handle = getattr(self.gui, key)
        known = self._known_values.get(id(handle), handle.value)
        self._write(handle, value=known)
        compat.resend_value(handle)
        self._refuse_watcher(client)
        self._changed()

    def _refuse_watcher(self, client) -> None:
        """Tell `client` (only) that its edit was refused: it may watch, not edit."""
        self.refused_edits += 1
        _notify(client, WATCHER_REFUSAL)

    def _refuse(self, text: str, client=None) -> None:
        self._show_message(f"Refused: {text}")
        if client is not None:
            _notify(client, text)

    # ================================================================= loading
    def _switch(self, scenario: Scenario, controller: str, client, message: str = "") -> None:
        """Load `scenario` with `controller` if its first step solves; refuse otherwise.

        The simulation is built and solved by a `"load"` job (on the worker when a time limit
        is set): until it is done the current session stays drawn, and a refusal restores
        the GUI to it.
        """

        def done(job: Job) -> None:
            if isinstance(job.error, Refused):
                self._refuse(str(job.error), client)
                self._sync_gui_to_state()
                return
            if job.error is not None:
                raise job.error
            first = job.value
            self.last_solve_time = first.elapsed
            self._load(scenario, controller, first.sim, first.results)
            self._show_message(message)

        self._run_job(
            Job(
                "load",
                lambda: first_step(scenario, controller),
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
        self.history = History(sim, scenario)
        self._view_k = None
        self.playing = False
        self._write(self.gui.play, label="Play")
        self._accum = 0.0
        self._selected_obstacle = 0
        self.options.selected = min(self.options.selected, sim.n_robots - 1)
        self._scene.vspace.place(*panel_placement(self.world_bounds()))
        position, look_at = self.camera_pose()
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at
        self._set_results(results)
        self._sync_gui_to_state()
        names = tuple(r.name for r in scenario.robots)
        self.gui.plots.make(names)
        self._write(self.gui.legend, content=legend_html(names, vspace=True))
        self._scene.reset_grid()
        self._changed()
        self._editor_dirty = True

    # ============================================================== library work
    def _settings(self) -> MPCSettings:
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

    def _run_job(self, job: Job) -> bool:
        """Run `job` (inline without a time limit, else on the worker); whether it is done.

        With a time limit the tick waits for the job until its deadline (the tick's start
        plus the limit of the settings in force, including those the job applies); a job
        still running then is collected by a later tick.
        """
        self._job = job
        deadline = self._deadline()
        if deadline is None:
            self._jobs.run_inline(job)
        else:
            self._jobs.submit(job)
            job.wait(max(0.0, deadline - time.perf_counter()))
        if self._collect():
            return True
        if not self._late:
            self._late = True
            self._changed()
        return False

    def _collect(self) -> bool:
        """Apply the outstanding job if it is done; whether none is outstanding now."""
        job = self._job
        if job is None:
            return True
        if not job.done:
            return False
        self._job = None
        self._late = False
        self._changed()
        if self._settings().time_limit is None:
            self._jobs.shutdown()  # no worker thread idles while nothing needs one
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
                    raise Refused(short(exc, self.scenario.source)) from exc
            return sim.solve()

        job = Job("solve", work, serial=self._serial, sim=sim, label="solving", settings=new)
        self._run_job(job)
        return not self._needs_solve

    def _set_results(self, results) -> None:
        self.results = results
        self._current = [overlay_from_result(r, self.sim.model) for r in results]
        self._needs_solve = False
        self._changed()
        self.gui.plots.dirty = True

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
            spec = ACTIONS.get(action)
            if self._job is not None and not (spec is not None and spec.view_only):
                held_actions = actions[idx:]
                break
            if not self._do_action(action, args, client):
                held_actions = actions[idx:]
                break
        held_fields: dict[str, object] = {}
        for key, field in FIELDS.items():
            if key not in fields_:
                continue
            if self._job is not None and not field.view_only:
                held_fields[key] = fields_[key]
            elif self._allowed(fields_[key]):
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
            self._changed()
        if self.playing:
            self._advance(now)
        self._last_tick = now
        if self._needs_solve and self._view_k is None:
            self._solve_current()
        drew = False
        if self.dirty:
            self.render(now)
            drew = True
        plots = self.gui.plots
        if plots.dirty and now - plots.last >= PLOT_PERIOD:
            plots.update(self.frame, self.history.series, self._live_input())
            plots.last = now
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
            self._moved_in_time()
            return True
        if self._job is not None or (self._needs_solve and not self._solve_current()):
            return False
        sim = self.sim
        before = sim.obstacles
        t_before = sim.t
        sim.make_step(self.results)
        self._serial += 1
        self.history.record_step(self._current, self._obstacle_names, before)
        self._needs_solve = True
        self._moved_in_time()
        end = self.scenario.duration
        if self.playing and t_before < end - 1e-9 <= sim.t:
            self.playing = False
            self._write(self.gui.play, label="Play")
            self._show_message(f"End of the scenario ({end:g} s): Play continues the run.")
        return True

    def _moved_in_time(self) -> None:
        """The shown step changed: the scene, the plots and the obstacle editor follow."""
        self._changed()
        self.gui.plots.dirty = True
        self._editor_dirty = True

    # ================================================================== actions
    def _do_action(self, action: str, args: tuple, client) -> bool:
        """Do one queued action; `False` when it must wait for a late job (kept queued)."""
        spec = ACTIONS.get(action)
        if spec is None:
            raise ValueError(f"unknown action {action!r}")
        if not spec.any_page and not self._allowed(client):
            self._refuse_watcher(client)
            return True
        return getattr(self, spec.handler)(action, args, client) is not False

    # ==================================================================== fields
    def _apply_field(self, key: str, client) -> None:
        """Apply the GUI field `key` (`gui.FIELDS`); a refused value is replaced by the kept one.

        Either way the value kept is sent to every browser (viser echoes an edit only to
        the clients other than its sender, so two senders could otherwise disagree).
        """
        field = FIELDS[key]
        handle = getattr(self.gui, key)
        try:
            try:
                value = field.parse(handle.value, self)
            except InputError as exc:
                self._refuse(str(exc), client)
                if field.shown is not None:
                    self._write(handle, value=field.shown(self))
                if field.restore is not None:
                    getattr(self, field.restore)()
                self._changed()
                return
            getattr(self, field.apply)(key, value, client)
        finally:
            self._known_values[id(handle)] = handle.value
            if client is not None:
                compat.resend_value(handle)

    # ================================================================== drawing
    def current_frame(self) -> Frame:
        """The frame to draw: the live step, or the recorded step of the time slider."""
        if self._view_k is not None:
            return self.history.frame(self._view_k)
        return self.history.frame(
            self.sim.log.n_steps, (self.results, self._current, tuple(self._obstacle_names))
        )

    def _live_input(self) -> np.ndarray:
        """Each robot's largest input component in the drawn frame [N]."""
        frame = self.frame
        if frame is not None and frame.live:
            return np.array([np.max(np.abs(r.input)) for r in self.results])
        step = 0 if frame is None else frame.step
        return self.history.series.input_at(step)

    def render(self, now: float | None = None) -> None:
        """Draw the current frame and the readouts (inside `server.atomic()`)."""
        now = time.perf_counter() if now is None else now
        t0 = time.perf_counter()
        edits = self._edits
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
        self._drawn = edits
        self.last_render_time = time.perf_counter() - t0

    def _update_gui(self, frame: Frame) -> None:
        g = self.gui
        n_steps = self.sim.log.n_steps
        self._write(g.time, max=max(n_steps, 1))
        self._write(g.time, value=frame.step)
        state = f"playing ×{self.speed:g}" if self.playing else "paused"
        job = self._job
        late = job.label if job is not None and self._late else None  # as `self.late` says
        if late is not None:
            state += f" · {late}… (late)"
        self._write(g.status, content=status(frame, n_steps, state, self.options.scale))
        self._write(g.live, disabled=frame.live)
        self._write(g.legend_folder, visible=self.options.show_legend)
        content = readout(
            frame,
            self.history,
            late=late,
            time_limit=self._settings().time_limit,
            solve_time=self.last_solve_time,
            render_time=self.last_render_time,
        )
        self._write(g.readout, content=content)
        if self._editor_dirty:
            self._sync_obstacle_editor()


def _notify(client, text: str) -> None:
    """A red "Refused" toast on `client`'s page; a page that left is no error."""
    with contextlib.suppress(Exception):  # a closed connection must not stop the loop
        client.add_notification("Refused", text, auto_close_seconds=6.0, color="red")
