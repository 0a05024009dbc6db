"""What the viewer's actions do: the handlers of `gui.ACTIONS`, and the exports.

`Actions` is a part of `ViewerApp` (a base class of it): each handler takes the action's
name, its arguments and the client that asked, and returns `False` when it must wait for
a late job (it is then kept queued). The exports are `ViewerApp`'s public methods too.
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

import numpy as np

from vompc_edu.mpc import Obstacles
from vompc_edu.scenario import (
    ObstacleSpec,
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_from_toml,
)
from vompc_edu.viewer.jobs import short
from vompc_edu.viewer.limits import MAX_COORDINATE_GUI, MAX_OBSTACLES_GUI, check_scenario

if TYPE_CHECKING:
    import threading
    from types import SimpleNamespace

    from vompc_edu.settings import MPCSettings
    from vompc_edu.sim import Simulation
    from vompc_edu.viewer.history import History
    from vompc_edu.viewer.scene import ViewOptions

__all__ = ["EXPORT_GIF_FRAMES", "Actions"]

EXPORT_GIF_FRAMES = 80
"""Most frames of the animation the viewer exports (a long run is thinned evenly)."""


class Actions:
    """The action handlers and the exports of `ViewerApp` (see the module docstring)."""

    if TYPE_CHECKING:
        # the state of `ViewerApp` this part reads and writes (set in `ViewerApp.__init__`
        # and `ViewerApp._load`), and the methods of its other parts that it calls
        gui: SimpleNamespace
        sim: Simulation
        scenario: Scenario
        controller: str
        history: History
        options: ViewOptions
        message: str
        playing: bool
        last_download: tuple[str, bytes] | None
        _state_lock: threading.RLock
        _obstacle_names: list[str]
        _selected_obstacle: int
        _serial: int
        _view_k: int | None
        _accum: float
        _editor_dirty: bool
        _needs_solve: bool

        def _settings(self) -> MPCSettings: ...
        def _changed(self) -> None: ...
        def _show_message(self, text: str) -> None: ...
        def _refuse(self, text: str, client=None) -> None: ...
        def _refuse_watcher(self, client) -> None: ...
        def _switch(
            self, scenario: Scenario, controller: str, client, message: str = ""
        ) -> None: ...
        def _step_once(self) -> bool: ...
        def _moved_in_time(self) -> None: ...
        def fit_view(self, client=None) -> None:
            """See `ViewerApp.fit_view`."""

        def _write(self, handle, **props) -> None: ...
        def _sync_gui_to_state(self) -> None: ...
        def _sync_obstacle_options(self) -> None: ...

    def export_scenario_toml(self) -> str:
        """The scenario as edited, as TOML (see `edited_scenario`)."""
        with self._state_lock:
            return self.edited_scenario().to_toml()

    def export_log_npz(self) -> bytes:
        """The run log as `.npz` bytes (`SimLog.load` reads it back)."""
        with self._state_lock:
            buffer = io.BytesIO()
            self.sim.log.save(buffer)
            return buffer.getvalue()

    def export_animation_gif(self, max_frames: int = EXPORT_GIF_FRAMES) -> bytes:
        """The run so far as an animated GIF (`vompc_edu.plots.animate_run`), as bytes."""
        import tempfile
        from pathlib import Path

        from vompc_edu.plots import animate_run

        with self._state_lock, tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.gif"
            animate_run(self.sim.log, path, max_frames=max_frames, dpi=64)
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

    def _act_play(self, action: str, _args, _client) -> None:
        play = (not self.playing) if action == "toggle_play" else action == "play"
        self.playing = play
        self._accum = 0.0
        self._write(self.gui.play, label="Pause" if play else "Play")
        if play and self.message.startswith("End of the scenario"):
            self._show_message("")
        self._changed()

    def _act_step(self, _action, _args, _client) -> bool:
        self.playing = False
        self._write(self.gui.play, label="Play")
        return self._step_once()

    def _act_reset(self, _action, _args, client) -> None:
        try:
            edited = self.edited_scenario()
        except ValueError as exc:
            self._refuse(f"cannot reset: {short(exc)}", client)
            return
        self._switch(edited, self.controller, client)

    def _act_live(self, _action, _args, _client) -> None:
        self._scrub(None)

    def _act_scrub(self, _action, args, client) -> None:
        k = args[0] if args else None
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            self._refuse(f"step must be an integer, got {k!r}", client)
            self._changed()
        else:
            self._scrub(int(k))

    def _act_export_toml(self, _action, _args, client) -> None:
        name = f"{self.scenario.name}_edited.toml"
        self._offer(name, self.edited_scenario().to_toml().encode(), client)

    def _act_export_log(self, _action, _args, client) -> None:
        try:
            content = self.export_log_npz()
        except ValueError as exc:
            self._refuse(f"cannot export the log: {short(exc)}", client)
            return
        self._offer(f"{self.scenario.name}_{self.controller}_log.npz", content, client)

    def _act_export_gif(self, _action, _args, client) -> None:
        try:
            content = self.export_animation_gif()
        except ValueError as exc:
            self._refuse(f"cannot export the animation: {short(exc)}", client)
            return
        self._offer(f"{self.scenario.name}_{self.controller}.gif", content, client)

    def _act_fit_view(self, _action, _args, client) -> None:
        self.fit_view(client)

    def _act_refused_drag(self, _action, _args, client) -> None:
        self._refuse_watcher(client)
        self._changed()

    def _act_upload(self, _action, args, client) -> None:
        name, content = args[0], args[1]
        try:
            scenario = scenario_from_toml(content, name or "<upload>")
            check_scenario(scenario)
        except (ScenarioError, ValueError) as exc:  # Refused and ScenarioError included
            self._refuse(short(exc), client)
            return
        self._switch(scenario, self.controller, client)

    def _act_load(self, _action, args, client) -> None:
        self._load_named(str(args[0]), client)

    def _act_add_obstacle(self, _action, _args, client) -> None:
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
        self._obstacle_names.append(f"obstacle{k}")
        self._set_obstacles(
            Obstacles(
                np.vstack([obs.positions, position[None]]),
                np.vstack([obs.velocities, np.zeros((1, 2))]),
                np.concatenate([obs.radii, [0.35]]),
            ),
            selected=len(self._obstacle_names) - 1,
        )

    def _act_remove_obstacle(self, _action, _args, client) -> None:
        if self._read_only(client):
            return
        obs = self.sim.obstacles
        j = self._selected_obstacle
        if not 0 <= j < len(obs):
            self._refuse("there is no obstacle to remove", client)
            return
        keep = np.arange(len(obs)) != j
        del self._obstacle_names[j]
        self._set_obstacles(
            Obstacles(obs.positions[keep], obs.velocities[keep], obs.radii[keep]),
            selected=max(0, min(j, len(self._obstacle_names) - 1)),
        )

    def _set_obstacles(self, obstacles: Obstacles, selected: int) -> None:
        """One obstacle more or fewer (`_obstacle_names` already say which)."""
        self.sim.set_obstacles(obstacles)
        self._serial += 1
        self.history.rename(self._obstacle_names)
        self._selected_obstacle = selected
        self._sync_obstacle_options()
        self._needs_solve = True
        self._changed()

    def _offer(self, name: str, content: bytes, client) -> None:
        self.last_download = (name, content)
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)

    def _scrub(self, k: int | None) -> None:
        n_steps = self.sim.log.n_steps
        self._view_k = None if k is None or k >= n_steps else max(int(k), 0)
        self._moved_in_time()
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
        self._changed()
        return True

    def _load_named(self, name: str, client) -> None:
        if name.endswith("(uploaded)"):
            if name != f"{self.scenario.name} (uploaded)":
                self._refuse(f"no uploaded scenario {name!r}", client)
                self._sync_gui_to_state()
            return
        try:
            scenario = load_scenario(name)
        except (ScenarioError, ValueError) as exc:
            self._refuse(short(exc), client)
            self._sync_gui_to_state()
            return
        self._switch(scenario, self.controller, client)
