"""What the viewer's GUI fields do once read: the `apply` methods of `gui.FIELDS`.

`FieldEdits` is a part of `ViewerApp` (a base class of it). Each method takes the field's
key, the value `gui.FIELDS[key].parse` read and the client that typed it. An edit of the
simulation (an obstacle, the MPC settings) counts one more state serial, so a result
computed for the state before it is dropped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vompc_edu.backends import UnknownSolverError, resolve_solver
from vompc_edu.checks import InputError
from vompc_edu.controllers import check_kind
from vompc_edu.mpc import Obstacles
from vompc_edu.scenario import ObstacleSpec, ScenarioError
from vompc_edu.viewer.gui import mpc_changes, solver_options
from vompc_edu.viewer.jobs import short
from vompc_edu.viewer.limits import number, vector

if TYPE_CHECKING:
    from types import SimpleNamespace

    from vompc_edu.scenario import Scenario
    from vompc_edu.settings import MPCSettings
    from vompc_edu.sim import Simulation
    from vompc_edu.viewer.scene import ViewOptions

__all__ = ["FieldEdits"]


class FieldEdits:
    """The field handlers of `ViewerApp` (see the module docstring)."""

    if TYPE_CHECKING:
        # the state of `ViewerApp` this part reads and writes (set in `ViewerApp.__init__`
        # and `ViewerApp._load`), and the methods of its other parts that it calls
        gui: SimpleNamespace
        sim: Simulation
        scenario: Scenario
        controller: str
        options: ViewOptions
        speed: float
        _obstacle_names: list[str]
        _selected_obstacle: int
        _serial: int
        _editor_dirty: bool
        _needs_solve: bool
        _pending_settings: MPCSettings | None

        def _settings(self) -> MPCSettings: ...
        def _changed(self) -> None: ...
        def _clear_refusal(self) -> None: ...
        def _refuse(self, text: str, client=None) -> None: ...
        def _switch(
            self, scenario: Scenario, controller: str, client, message: str = ""
        ) -> None: ...
        def _write(self, handle, **props) -> None: ...
        def _sync_mpc_gui(self) -> None: ...
        def edited_scenario(self) -> Scenario:
            """See `Actions.edited_scenario`."""

        def _scrub(self, k: int | None) -> None: ...
        def _read_only(self, client) -> bool: ...
        def _load_named(self, name: str, client) -> None: ...

    def _apply_speed(self, _key, value: float, _client) -> None:
        self.speed = value
        self._changed()

    def _apply_time(self, _key, value: int, _client) -> None:
        self._scrub(value)

    def _apply_robot(self, _key, value: int, _client) -> None:
        self.options.selected = value
        self._changed()

    def _apply_obstacle(self, _key, value: int | None, _client) -> None:
        if value is not None:
            self._selected_obstacle = value
            self._editor_dirty = True
            self._changed()

    def _apply_obstacle_field(self, key: str, value, client) -> None:
        self._edit_obstacle(self._selected_obstacle, client=client, **{key[4:]: value})

    def _apply_scale(self, _key, value: float, _client) -> None:
        self.options.scale = value
        self._changed()

    def _apply_view(self, key: str, value: bool, _client) -> None:
        setattr(self.options, key, value)
        self._changed()

    def _apply_controller(self, _key, kind, client) -> None:
        if kind == self.controller:
            return
        try:
            check_kind(kind)
        except InputError as exc:
            self._refuse(str(exc), client)
            self._write(self.gui.controller, value=self.controller)
            return
        try:
            edited = self.edited_scenario()
        except ValueError as exc:
            self._refuse(short(exc), client)
            self._write(self.gui.controller, value=self.controller)
            return
        self._switch(edited, kind, client, f"Controller {kind}: the run restarted at t = 0.")

    def _apply_scenario(self, _key, value, client) -> None:
        if value != self.scenario.name:
            self._load_named(str(value), client)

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
            self._changed()
            return False
        name = self._obstacle_names[j]
        try:
            # the viewer's own bounds first, then the scenario's checks of the whole obstacle
            p = obs.positions[j] if position is None else np.array(vector("position", position))
            v = obs.velocities[j] if velocity is None else np.array(vector("velocity", velocity))
            r = obs.radii[j] if radius is None else number("radius", radius, positive=True)
            spec = ObstacleSpec(name=name, position=p, velocity=v, radius=r)
        except (ValueError, TypeError) as exc:  # InputError and ScenarioError included
            self._refuse(f"{name}: {short(exc)}", client)
            self._editor_dirty = True
            self._changed()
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
        self._changed()
        if not from_gizmo or j == self._selected_obstacle:
            self._editor_dirty = True
        self._clear_refusal()
        return True

    def _apply_mpc(self, key: str, _value, client) -> None:
        """Check the MPC fields; accepted settings are applied by the next solve job."""
        g, sim = self.gui, self.sim
        old = self._settings()
        if key == "backend" and g.backend.value in g.backend.options:
            solvers = solver_options(str(g.backend.value))
            self._write(g.solver, options=solvers)
            if g.solver.value not in solvers:
                self._write(g.solver, value="auto")
        try:
            changes = mpc_changes(g, g.solver.options)
            new = self.scenario.replace(mpc=old).with_mpc(**changes).mpc
            if new == old:
                self._sync_mpc_gui()  # e.g. 0.0 written back as the time limit's "none"
                return
            if sim.kind != "orca":
                resolve_solver(new.backend, new.solver, sim.controllers[0].structure)
        except (ScenarioError, UnknownSolverError, ValueError, TypeError) as exc:
            self._refuse(short(exc, self.scenario.source), client)
            self._sync_mpc_gui()
            return
        self._pending_settings = new
        self._serial += 1
        self._needs_solve = True
        self._changed()
        self._clear_refusal()
