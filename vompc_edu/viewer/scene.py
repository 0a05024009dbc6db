"""The viewer's scene: stable node names, handles created once and updated in place.

`NodeRegistry` owns every scene node. A node is created the first time its name is needed
and never removed: when the thing it shows goes away (an obstacle removed, a robot of a
smaller scenario) it is hidden and reused later. Properties are sent to the browser only
when they change, so a paused viewer sends nothing and a long session holds a bounded set
of nodes and messages.

Node names (`i` a robot, `j` an obstacle, `m` a half-plane source of robot `i`):

```
/grid                      metre grid of the plane
/leader/path, /leader/now  the virtual leader's path and position
/slots/{i}                 formation slot p_r + d_i
/links                     formation links between neighbours
/robots/{i}                robot frame; /body, /heading, /label, /velocity under it
/obstacles/{j}             drag gizmo (plane-locked); /body, /safety, /velocity, /label
/trails/robots/{i}, /trails/obstacles/{j}
/horizons/{i}              predicted positions; /points under it
/vo/{i}                    robot i's velocity-space overlay; /speed, /speed/label, /planned
/vo/{i}/{m}                VO cone of source m: /fill, /edge, /vrel, /escape
/oca/{i}/{m}               OCA half-plane of source m: /line, /shade, /later
/vspace/...                the selected robot's velocity-space panel (`vspace`)
```
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from vompc_edu.palette import OBSTACLE_RGB, RGB, ROBOT_RGB, ROLE_RGB, obstacle_rgb, robot_rgb
from vompc_edu.viewer import _viser_compat as compat
from vompc_edu.viewer.drawing import (
    VO_ARC_POINTS,
    RobotOverlay,
    disc_mesh,
    fan_faces,
    halfplane_segment,
    halfplane_shade,
    polygon_distance,
    polyline_segments,
    segments_3d,
    to_world,
    unit_circle_segments,
    vo_polygon,
)
from vompc_edu.viewer.vspace import VelocityPanel

if TYPE_CHECKING:
    from viser import SceneNodeHandle

__all__ = ["COLORS", "Frame", "NodeRegistry", "ViewOptions", "ViewerScene"]

COLORS = {"robots": list(ROBOT_RGB), "obstacles": list(OBSTACLE_RGB), **ROLE_RGB}
"""The shared palette of `vompc_edu.palette`, by role."""

# drawing heights [m] so the flat layers do not fight for depth
Z = {
    "leader": 0.003,
    "trail": 0.004,
    "slot": 0.005,
    "obstacle": 0.006,
    "safety": 0.007,
    "link": 0.008,
    "shade": 0.010,
    "vo_fill": 0.012,
    "vo_edge": 0.014,
    "oca": 0.016,
    "horizon": 0.018,
    "arrow": 0.03,
}

_DISC = disc_mesh(48)
_CIRCLE = unit_circle_segments(48)
_FAN = fan_faces(VO_ARC_POINTS + 2)
_SHADE_FACES = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
_DUMMY_SEGMENT = np.zeros((1, 2, 3))
_DUMMY_ARROW = np.array([[[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0]]])
MAX_TRAIL_POINTS = 2000
"""Longest trail drawn (oldest points dropped) [points]."""


robot_color = robot_rgb
"""Colour of robot `i` (cycled), the one of the matplotlib figures."""
obstacle_color = obstacle_rgb
"""Colour of obstacle `j` (cycled); its VO cone has the same colour."""


def _darker(color: RGB, amount: float) -> RGB:
    """`color` scaled towards black by `amount` in [0, 1]."""
    r, g, b = color
    return round(r * (1.0 - amount)), round(g * (1.0 - amount)), round(b * (1.0 - amount))


@functools.lru_cache(maxsize=1024)
def _lighter_cached(color: tuple[int, ...], amount: float) -> np.ndarray:
    c = np.asarray(color, dtype=float)
    out = np.clip(np.round(c + (255.0 - c) * amount), 0, 255).astype(np.uint8)
    out.flags.writeable = False
    return out


def _lighter(color, amount: float) -> np.ndarray:
    """`color` blended towards white by `amount` in [0, 1]: fainter on the white page."""
    return _lighter_cached(tuple(int(c) for c in color), round(float(amount), 4))


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    """Quaternion `wxyz` of a rotation by `angle` [rad] about +z."""
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        return (
            a_arr.shape == b_arr.shape
            and a_arr.dtype == b_arr.dtype
            and a_arr.tobytes() == b_arr.tobytes()
        )
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


class NodeRegistry:
    """Scene nodes by stable name, created once, updated only when a property changes."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.nodes: dict[str, SceneNodeHandle] = {}
        self._sent: dict[str, dict[str, object]] = {}
        self.updates = 0
        """Property assignments sent so far (for the benchmark and tests)."""

    def __len__(self) -> int:
        return len(self.nodes)

    def __contains__(self, name: str) -> bool:
        return name in self.nodes

    def get(self, name: str, factory: Callable[[str], SceneNodeHandle]):
        """The node `name`, created by `factory(name)` the first time it is asked for."""
        handle = self.nodes.get(name)
        if handle is None:
            handle = factory(name)
            self.nodes[name] = handle
            self._sent[name] = {}
        return handle

    def set(self, name: str, **props) -> None:
        """Assign properties of an existing node, sending only those that changed.

        `position` is compared with the handle's own pose, which viser keeps in step with
        a browser dragging a gizmo, so a pose the browser moved is always put back.
        """
        handle = self.nodes[name]
        sent = self._sent[name]
        for key, value in props.items():
            # callers pass freshly built arrays and never change them afterwards
            if key == "position":
                current = np.asarray(getattr(handle, "position", (np.inf,) * 3), dtype=float)
                diff = np.abs(current - np.asarray(value, dtype=float))
                if current.shape == (3,) and float(diff.max()) <= 1e-9:
                    sent[key] = value
                    continue
            elif key in sent and _same(sent[key], value):
                continue
            setattr(handle, key, value)
            sent[key] = value
            self.updates += 1

    def resend_position(self, name: str, position) -> None:
        """Set `name`'s position and send it to every client even if the handle holds it.

        A gizmo dragged by one browser is echoed by viser to the *other* browsers only; two
        browsers dragging at once could each keep the other's pose. The message is queued
        directly (viser's setter skips a pose the handle already holds).
        """
        handle = self.nodes[name]
        value = np.asarray(position, dtype=float).reshape(3)
        handle.position = value
        self._sent[name]["position"] = value
        compat.resend_position(handle, name, value)
        self.updates += 1

    def hide(self, name: str) -> None:
        """Hide `name` if it exists."""
        if name in self.nodes:
            self.set(name, visible=False)

    def names(self, prefix: str = "") -> list[str]:
        """Names of the nodes under `prefix`."""
        return sorted(n for n in self.nodes if n.startswith(prefix))


@dataclass
class ViewOptions:
    """What the scene shows; edited from the GUI."""

    selected: int = 0
    """Robot whose velocity-space overlays are drawn."""
    all_robots: bool = False
    """Draw the overlays of every robot, not only the selected one."""
    show_vo: bool = True
    show_oca: bool = True
    show_robot_vo: bool = False
    """Also draw the cones and half-planes induced by the other robots."""
    show_later: bool = True
    """Fainter half-planes of later horizon steps."""
    show_unreachable: bool = False
    """Also draw cones the robot cannot reach and rows that cannot bind: a cone that misses
    the speed disc $|v| \\le v_{max}$, a half-plane $n \\cdot v \\le c$ with $c > v_{max}$ (the
    whole disc allowed)."""
    show_horizons: bool = True
    show_trails: bool = True
    show_legend: bool = True
    """Show the legend in the GUI panel."""
    show_vspace: bool = True
    """Draw the velocity-space panel of the selected robot beside the world."""
    scale: float = 4.0
    """Velocity drawing scale $S$ [m per m/s]: 1 m/s is drawn as `scale` metres."""
    update_trails: bool = True
    """Resend the trails this frame (the app throttles them while playing fast)."""


@dataclass
class Frame:
    """Everything drawn at one instant: a recorded step of the log or the live step."""

    step: int
    t: float
    live: bool
    names: tuple[str, ...]
    positions: np.ndarray
    headings: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    safety_radii: np.ndarray
    predictions: np.ndarray
    """`(n, N + 1, 2)` predicted positions [m] of each robot's plan at this step."""
    slots: np.ndarray
    leader: np.ndarray
    links: list[tuple[int, int]]
    obstacle_names: tuple[str, ...]
    obstacle_positions: np.ndarray
    obstacle_velocities: np.ndarray
    obstacle_radii: np.ndarray
    overlays: list[RobotOverlay | None]
    tau: float
    vmax: float
    leader_path: np.ndarray
    robot_trails: np.ndarray
    """`(samples, n, 2)` [m] positions up to this instant."""
    obstacle_trails: list[np.ndarray] = field(default_factory=list)
    """Per obstacle `(k, 2)` [m]; NaN rows break the line (absent, or moved by hand)."""
    preferred_velocities: np.ndarray | None = None
    """`(n, 2)` each robot's preferred (reference) velocity [m/s], for the panel."""

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return len(self.names)

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles present."""
        return len(self.obstacle_names)


class ViewerScene:
    """Draws a `Frame` with the nodes of a `NodeRegistry` (see the module docstring)."""

    def __init__(self, server) -> None:
        self.server = server
        self.scene = server.scene
        self.nodes = NodeRegistry(server.scene)
        self.obstacle_gizmo_callback: Callable[[int, object], object] | None = None
        self._pose_lock = threading.Lock()
        """Guards `_dragging` and `_resend_pose`, written by gizmo callbacks."""
        self._dragging: set[int] = set()
        self._resend_pose: set[int] = set()
        self._grid_extent: tuple[float, float, float, float] | None = None
        self.last_drawn: dict[str, np.ndarray] = {}
        """World geometry of the last frame by node name (for tests and the benchmark)."""
        self._hold: set[int] = set()
        self.vspace = VelocityPanel(self)
        """The velocity-space panel beside the world (`vompc_edu.viewer.vspace`)."""

    # ------------------------------------------------------------------ factories
    def _frame(self, name: str):
        return self.scene.add_frame(name, show_axes=False)

    def _lines(self, color, thickness: float = 2.0) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            return self.scene.add_line_segments(
                name,
                _DUMMY_SEGMENT,
                color,
                thickness=thickness,
                thickness_units="screen",
                visible=False,
            )

        return make

    def _mesh(
        self, vertices, faces, color, opacity: float | None
    ) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            return self.scene.add_mesh_simple(
                name,
                np.asarray(vertices, dtype=np.float32),
                np.asarray(faces, dtype=np.uint32),
                color=color,
                opacity=opacity,
                side="double",
                flat_shading=True,
                cast_shadow=False,
                receive_shadow=False,
                visible=False,
            )

        return make

    def _arrow(self, color, shaft: float = 0.02) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            return self.scene.add_arrows(
                name,
                _DUMMY_ARROW,
                color,
                shaft_radius=shaft,
                head_radius=2.8 * shaft,
                head_length=6.0 * shaft,
                visible=False,
            )

        return make

    def _sphere(self, color, radius: float) -> Callable[[str], SceneNodeHandle]:
        """A sphere of `radius` [m] resting on the ground (z = 0) at its node's origin."""

        def make(name: str):
            return self.scene.add_icosphere(
                name, radius=radius, color=color, subdivisions=2, position=(0.0, 0.0, radius)
            )

        return make

    def _points(self, color, size: float) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            return self.scene.add_point_cloud(
                name,
                np.zeros((1, 3), dtype=np.float32),
                np.asarray(color, dtype=np.uint8),
                point_size=size,
                point_shape="circle",
                visible=False,
            )

        return make

    def _label(self, text: str) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            return self.scene.add_label(
                name,
                text,
                font_size_mode="screen",
                font_screen_scale=0.8,
                depth_test=False,
                anchor="bottom-left",
                visible=False,
            )

        return make

    def _gizmo(self, j: int) -> Callable[[str], SceneNodeHandle]:
        def make(name: str):
            handle = self.scene.add_transform_controls(
                name,
                scale=0.9,
                active_axes=(True, True, False),
                disable_rotations=True,
                translation_limits=((-1e4, 1e4), (-1e4, 1e4), (0.0, 0.0)),
                depth_test=False,
                visible=False,
            )
            if self.obstacle_gizmo_callback is not None:
                callback = self.obstacle_gizmo_callback

                async def on_update(event, _j=j) -> None:
                    # async: run on viser's event loop in arrival order (start, update, end)
                    callback(_j, event)

                handle.on_update(on_update)
            return handle

        return make

    # ------------------------------------------------------------------- drawing
    def set_dragging(self, j: int, active: bool) -> None:
        """Mark gizmo `j` as held by a browser (its pose is then left to the browser).

        When the drag ends, the next `draw` sends the gizmo's pose to every browser.
        """
        with self._pose_lock:
            if active:
                self._dragging.add(j)
                self._resend_pose.discard(j)
            else:
                self._dragging.discard(j)
                self._resend_pose.add(j)

    @property
    def dragging(self) -> frozenset[int]:
        """Obstacles whose gizmo a browser holds now."""
        with self._pose_lock:
            return frozenset(self._dragging)

    @property
    def pose_resend_pending(self) -> bool:
        """Whether a finished drag waits for `draw` to send its gizmo's pose to all."""
        with self._pose_lock:
            return bool(self._resend_pose)

    def draw(self, frame: Frame, options: ViewOptions, hold=()) -> None:
        """Update every node to show `frame` (call inside `server.atomic()`).

        The gizmos of the obstacles in `hold` (moves not applied yet) keep their pose.
        """
        self.last_drawn = {}
        self._hold = set(hold)
        self._draw_grid(frame)
        self._draw_leader(frame)
        self._draw_robots(frame, options)
        self._draw_obstacles(frame, options)
        self._draw_horizons(frame, options)
        if options.update_trails:
            self._draw_trails(frame, options)
        self._draw_overlays(frame, options)
        self.vspace.draw(frame, options, self.last_drawn)

    def _draw_grid(self, frame: Frame) -> None:
        pts = [frame.positions, frame.slots, frame.leader_path]
        if frame.n_obstacles:
            pts.append(frame.obstacle_positions)
        allp = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts])
        allp = allp[np.all(np.isfinite(allp), axis=1)]
        lo = np.floor(allp.min(axis=0)) - 4 if allp.size else np.array([-10.0, -10.0])
        hi = np.ceil(allp.max(axis=0)) + 4 if allp.size else np.array([10.0, 10.0])
        lo, hi = np.maximum(lo, -200.0), np.minimum(hi, 200.0)
        extent = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        if self._grid_extent is not None:
            old = self._grid_extent
            if (
                old[0] <= extent[0]
                and old[1] <= extent[1]
                and old[2] >= extent[2]
                and old[3] >= extent[3]
            ):
                return
            extent = (
                min(old[0], extent[0]),
                min(old[1], extent[1]),
                max(old[2], extent[2]),
                max(old[3], extent[3]),
            )
        self._grid_extent = extent
        width, height = extent[2] - extent[0], extent[3] - extent[1]
        center = ((extent[0] + extent[2]) / 2, (extent[1] + extent[3]) / 2, 0.0)

        def make(name: str):
            return self.scene.add_grid(
                name,
                width=width,
                height=height,
                plane="xy",
                cell_size=1.0,
                cell_thickness=1.0,
                section_size=5.0,
                section_thickness=1.6,
                cell_color=(215, 215, 215),
                section_color=(160, 160, 160),
                shadow_opacity=0.0,
                position=center,
            )

        self.nodes.get("/grid", make)
        self.nodes.set("/grid", width=width, height=height, position=np.array(center))

    def reset_grid(self) -> None:
        """Fit the grid afresh at the next draw (another scenario: it may be smaller)."""
        self._grid_extent = None

    def _draw_leader(self, frame: Frame) -> None:
        nodes = self.nodes
        nodes.get("/leader/path", self._lines(COLORS["leader"], 1.5))
        seg = polyline_segments(frame.leader_path, Z["leader"])
        if seg.shape[0]:
            nodes.set("/leader/path", points=seg, visible=True)
        else:
            nodes.set("/leader/path", visible=False)
        nodes.get("/leader/now", self._points(COLORS["leader"], 0.12))
        nodes.set("/leader/now", points=np.array([[*frame.leader, Z["leader"]]]), visible=True)
        # formation slots and links
        n = frame.n_robots
        for i in range(n):
            name = f"/slots/{i}"
            nodes.get(name, self._lines(robot_color(i), 1.5))
            nodes.set(
                name,
                points=_CIRCLE * np.array([frame.radii[i], frame.radii[i], 0.0])
                + np.array([*frame.slots[i], Z["slot"]]),
                visible=True,
            )
        self._hide_indexed("/slots/", n)
        nodes.get("/links", self._lines(COLORS["link"], 1.2))
        if frame.links:
            a = np.array([frame.positions[i] for i, _ in frame.links])
            b = np.array([frame.positions[j] for _, j in frame.links])
            nodes.set(
                "/links", points=segments_3d(np.stack([a, b], axis=1), Z["link"]), visible=True
            )
        else:
            nodes.set("/links", visible=False)

    def _hide_indexed(self, prefix: str, count: int) -> None:
        """Hide `prefix{k}` for every existing `k >= count`."""
        k = count
        while f"{prefix}{k}" in self.nodes:
            self.nodes.set(f"{prefix}{k}", visible=False)
            k += 1

    def _draw_robots(self, frame: Frame, options: ViewOptions) -> None:
        nodes = self.nodes
        S = options.scale
        for i in range(frame.n_robots):
            base = f"/robots/{i}"
            r = float(frame.radii[i])
            color = robot_color(i)
            nodes.get(base, self._frame)
            nodes.set(base, position=np.array([*frame.positions[i], 0.0]), visible=True)
            nodes.get(f"{base}/body", self._sphere(color, r))
            nodes.set(f"{base}/body", radius=r, position=np.array([0.0, 0.0, r]), visible=True)
            nodes.get(f"{base}/heading", self._lines((20, 20, 20), 2.5))
            nodes.set(
                f"{base}/heading",
                points=np.array([[[0.0, 0.0, 2 * r], [2.2 * r, 0.0, 2 * r]]]),
                wxyz=np.array(_quat_z(float(frame.headings[i]))),
                visible=True,
            )
            nodes.get(f"{base}/label", self._label(frame.names[i]))
            nodes.set(
                f"{base}/label",
                text=f"{i}: {frame.names[i]}",
                position=np.array([r, r, 2 * r]),
                visible=True,
            )
            nodes.get(f"{base}/velocity", self._arrow(color))
            self._set_arrow(
                f"{base}/velocity",
                np.zeros(2),
                S * frame.velocities[i],
                Z["arrow"],
            )
        self._hide_indexed("/robots/", frame.n_robots)

    def _set_arrow(self, name: str, start, vector, z: float, visible: bool = True) -> None:
        vec = np.asarray(vector, dtype=float)
        if not visible or not np.all(np.isfinite(vec)) or float(np.hypot(*vec)) < 1e-4:
            self.nodes.set(name, visible=False)
            return
        s = np.asarray(start, dtype=float)
        pts = np.array([[[s[0], s[1], z], [s[0] + vec[0], s[1] + vec[1], z]]])
        self.nodes.set(name, points=pts, visible=True)
        self.last_drawn[name] = pts

    def _draw_obstacles(self, frame: Frame, options: ViewOptions) -> None:
        nodes = self.nodes
        S = options.scale
        sel = min(max(options.selected, 0), max(frame.n_robots - 1, 0))
        r_rob = float(frame.safety_radii[sel]) if frame.n_robots else 0.0
        verts, faces = _DISC
        with self._pose_lock:
            left_alone = self._dragging | self._hold
            resend = self._resend_pose - left_alone
        for j in range(frame.n_obstacles):
            base = f"/obstacles/{j}"
            p = frame.obstacle_positions[j]
            nodes.get(base, self._gizmo(j))
            if j in resend:
                nodes.resend_position(base, np.array([p[0], p[1], 0.0]))
            elif j not in left_alone:
                nodes.set(base, position=np.array([p[0], p[1], 0.0]))
            nodes.set(base, visible=True)
            r = float(frame.obstacle_radii[j])
            color = obstacle_color(j)
            nodes.get(f"{base}/body", self._mesh(verts, faces, color, 0.85))
            nodes.set(
                f"{base}/body",
                scale=(r, r, 1.0),
                color=color,
                position=np.array([0.0, 0.0, Z["obstacle"]]),
                visible=True,
            )
            nodes.get(f"{base}/safety", self._lines(COLORS["safety"], 1.5))
            R = r + r_rob
            nodes.set(
                f"{base}/safety",
                points=_CIRCLE * np.array([R, R, 0.0]) + np.array([0.0, 0.0, Z["safety"]]),
                visible=True,
            )
            nodes.get(f"{base}/velocity", self._arrow(_darker(color, 0.3)))
            self._set_arrow(
                f"{base}/velocity", np.zeros(2), S * frame.obstacle_velocities[j], Z["arrow"]
            )
            nodes.get(f"{base}/label", self._label(frame.obstacle_names[j]))
            nodes.set(
                f"{base}/label",
                text=frame.obstacle_names[j],
                position=np.array([0.7 * r, -1.4 * r, 0.05]),
                visible=True,
            )
            self.last_drawn[base] = np.array([p[0], p[1]])
        with self._pose_lock:
            # sent now, or the obstacle is gone
            self._resend_pose -= resend | {j for j in self._resend_pose if j >= frame.n_obstacles}
        self._hide_indexed("/obstacles/", frame.n_obstacles)

    def _draw_horizons(self, frame: Frame, options: ViewOptions) -> None:
        nodes = self.nodes
        for i in range(frame.n_robots):
            name = f"/horizons/{i}"
            color = robot_color(i)
            nodes.get(name, self._lines(color, 2.0))
            nodes.get(f"{name}/points", self._points(_lighter(color, 0.2), 0.045))
            pred = np.asarray(frame.predictions[i], dtype=float)
            ok = options.show_horizons and pred.shape[0] >= 2 and bool(np.all(np.isfinite(pred)))
            if not ok:
                nodes.set(name, visible=False)
                continue
            seg = polyline_segments(pred, Z["horizon"])
            nodes.set(name, points=seg, visible=True)
            pts = np.column_stack([pred, np.full(pred.shape[0], Z["horizon"])])
            nodes.set(f"{name}/points", points=pts.astype(np.float32), visible=True)
            self.last_drawn[name] = pred
        self._hide_indexed("/horizons/", frame.n_robots)

    def _draw_trails(self, frame: Frame, options: ViewOptions) -> None:
        nodes = self.nodes
        trails = np.asarray(frame.robot_trails, dtype=float)
        for i in range(frame.n_robots):
            name = f"/trails/robots/{i}"
            nodes.get(name, self._lines(_lighter(robot_color(i), 0.45), 1.5))
            pts = trails[-MAX_TRAIL_POINTS:, i] if trails.ndim == 3 else np.zeros((0, 2))
            seg = polyline_segments(pts, Z["trail"])
            if options.show_trails and seg.shape[0]:
                nodes.set(name, points=seg, visible=True)
            else:
                nodes.set(name, visible=False)
        self._hide_indexed("/trails/robots/", frame.n_robots)
        for j in range(frame.n_obstacles):
            name = f"/trails/obstacles/{j}"
            nodes.get(name, self._lines(_lighter(obstacle_color(j), 0.4), 1.5))
            pts = (
                frame.obstacle_trails[j][-MAX_TRAIL_POINTS:]
                if j < len(frame.obstacle_trails)
                else np.zeros((0, 2))
            )
            seg = polyline_segments(pts, Z["trail"])
            keep = np.all(np.isfinite(seg), axis=(1, 2)) if seg.shape[0] else np.zeros(0, bool)
            seg = seg[keep]
            if options.show_trails and seg.shape[0]:
                nodes.set(name, points=seg, visible=True)
            else:
                nodes.set(name, visible=False)
        self._hide_indexed("/trails/obstacles/", frame.n_obstacles)

    # ------------------------------------------------------------- VO overlays
    def _source_color(self, source: tuple[str, int]) -> RGB:
        kind, idx = source
        return obstacle_color(idx) if kind == "obstacle" else robot_color(idx)

    def _draw_overlays(self, frame: Frame, options: ViewOptions) -> None:
        n = frame.n_robots
        sel = min(max(options.selected, 0), max(n - 1, 0))
        for i in range(n):
            shown = (options.all_robots or i == sel) and frame.overlays[i] is not None
            self.nodes.get(f"/vo/{i}", self._frame)
            self.nodes.get(f"/oca/{i}", self._frame)
            if not shown:
                self.nodes.set(f"/vo/{i}", visible=False)
                self.nodes.set(f"/oca/{i}", visible=False)
                continue
            self._draw_robot_overlay(frame, options, i)
        self._hide_indexed("/vo/", n)
        self._hide_indexed("/oca/", n)

    def _draw_robot_overlay(self, frame: Frame, options: ViewOptions, i: int) -> None:
        nodes = self.nodes
        ov = frame.overlays[i]
        assert ov is not None
        S = options.scale
        p_a = np.asarray(frame.positions[i], dtype=float)
        v_a = ov.velocity
        tip = to_world(p_a, v_a, S)
        color = robot_color(i)
        nodes.set(f"/vo/{i}", visible=options.show_vo or options.show_oca)
        nodes.set(f"/oca/{i}", visible=options.show_oca)
        # speed limit circle with the drawing scale
        R = S * frame.vmax
        nodes.get(f"/vo/{i}/speed", self._lines(_lighter(color, 0.35), 1.2))
        nodes.set(
            f"/vo/{i}/speed",
            points=_CIRCLE * np.array([R, R, 0.0]) + np.array([*p_a, Z["vo_edge"]]),
            visible=True,
        )
        nodes.get(f"/vo/{i}/speed/label", self._label(""))
        nodes.set(
            f"/vo/{i}/speed/label",
            text=f"|v| ≤ {frame.vmax:.2f} m/s · 1 m/s = {S:g} m",
            position=np.array([p_a[0] + 0.72 * R, p_a[1] + 0.72 * R, Z["vo_edge"]]),
            visible=True,
        )
        nodes.get(f"/vo/{i}/planned", self._points((0, 0, 0), 0.09))
        planned = to_world(p_a, ov.planned_velocity, S)
        nodes.set(
            f"/vo/{i}/planned",
            points=np.array([[planned[0], planned[1], Z["arrow"]]], dtype=np.float32),
            visible=True,
        )
        self.last_drawn[f"/vo/{i}/planned"] = planned
        v_b = ov.source_velocity()
        active = ov.active()
        extent = max(2.0 * frame.vmax, 1e-3)
        half = 1.0 * max(frame.vmax, 0.05)
        for m in range(ov.n_sources):
            src_color = self._source_color(ov.sources[m])
            group = f"/vo/{i}/{m}"
            oca = f"/oca/{i}/{m}"
            nodes.get(group, self._frame)
            nodes.get(oca, self._frame)
            if ov.sources[m][0] == "robot" and not options.show_robot_vo:
                nodes.set(group, visible=False)
                nodes.set(oca, visible=False)
                continue
            nodes.set(group, visible=options.show_vo)
            hot = bool(active[0, m])
            line_color = COLORS["slack"] if hot else _darker(src_color, 0.25)
            # legs long enough to cover the speed disc, whatever the source's speed
            reach_extent = max(extent, float(np.hypot(*v_b[m])) + frame.vmax)
            poly = vo_polygon(ov.p_rel[m], ov.radius[m], frame.tau, reach_extent)
            reach = frame.vmax
            if (
                poly is not None
                and not options.show_unreachable
                and polygon_distance(v_b[m] + poly, np.zeros(2)) > reach
            ):
                poly = None  # no reachable velocity lies in this cone
            nodes.get(
                f"{group}/fill", self._mesh(np.zeros((VO_ARC_POINTS + 2, 3)), _FAN, src_color, 0.16)
            )
            nodes.get(f"{group}/edge", self._lines(src_color, 1.6))
            if poly is None:
                nodes.set(f"{group}/fill", visible=False)
                nodes.set(f"{group}/edge", visible=False)
            else:
                world = to_world(p_a, v_b[m] + poly, S)
                verts = np.column_stack([world, np.full(world.shape[0], Z["vo_fill"])])
                nodes.set(
                    f"{group}/fill",
                    vertices=verts.astype(np.float32),
                    color=src_color,
                    visible=True,
                )
                nodes.set(
                    f"{group}/edge", points=polyline_segments(world, Z["vo_edge"]), visible=True
                )
                self.last_drawn[f"{group}/fill"] = world
            apex = to_world(p_a, v_b[m], S)
            nodes.get(f"{group}/vrel", self._arrow(src_color, 0.012))
            self._set_arrow(f"{group}/vrel", apex, tip - apex, Z["arrow"])
            nodes.get(f"{group}/escape", self._arrow(COLORS["escape"], 0.014))
            self._set_arrow(f"{group}/escape", tip, S * ov.escape[m], Z["arrow"] + 0.002)
            # OCA half-plane of step 0 and fainter later steps
            nodes.set(oca, visible=options.show_oca)
            nodes.get(f"{oca}/line", self._lines(line_color, 2.4))
            nodes.get(
                f"{oca}/shade",
                self._mesh(np.zeros((4, 3)), _SHADE_FACES, COLORS["forbidden"], 0.14),
            )
            nodes.get(f"{oca}/later", self._lines(COLORS["forbidden"], 1.0))
            normal, offset = ov.normals[0, m], float(ov.offsets[0, m])
            binds = options.show_unreachable or offset <= reach or hot
            if not binds:
                nodes.set(f"{oca}/line", visible=False)
                nodes.set(f"{oca}/shade", visible=False)
                nodes.set(f"{oca}/later", visible=False)
                continue
            seg_v = halfplane_segment(normal, offset, v_a, half)
            seg_w = to_world(p_a, seg_v, S)
            nodes.set(
                f"{oca}/line",
                points=segments_3d(seg_w[None], Z["oca"]),
                colors=np.array(line_color, dtype=np.uint8),
                thickness=4.0 if hot else 2.4,
                visible=True,
            )
            shade_w = to_world(p_a, halfplane_shade(normal, offset, v_a, half, 0.25 * half), S)
            nodes.set(
                f"{oca}/shade",
                vertices=np.column_stack([shade_w, np.full(4, Z["shade"])]).astype(np.float32),
                color=COLORS["slack"] if hot else COLORS["forbidden"],
                opacity=0.32 if hot else 0.14,
                visible=True,
            )
            self.last_drawn[f"{oca}/line"] = seg_w
            self.last_drawn[f"{oca}/shade"] = shade_w
            later = self._later_segments(ov, m, v_a, half, p_a, S, active, options, reach)
            if options.show_later and later is not None:
                pts, cols = later
                nodes.set(f"{oca}/later", points=pts, colors=cols, visible=True)
            else:
                nodes.set(f"{oca}/later", visible=False)
        self._hide_indexed(f"/vo/{i}/", ov.n_sources)
        self._hide_indexed(f"/oca/{i}/", ov.n_sources)

    def _later_segments(self, ov: RobotOverlay, m: int, v_a, half, p_a, S, active, options, reach):
        n_steps = ov.steps.size
        if n_steps <= 1:
            return None
        keep = np.arange(1, n_steps)
        if not options.show_unreachable:
            keep = keep[(ov.offsets[keep, m] <= reach) | active[keep, m]]
        if keep.size == 0:
            return None
        normals = ov.normals[keep, m]
        offsets = ov.offsets[keep, m]
        foot = v_a[None] - ((normals @ v_a) - offsets)[:, None] * normals
        tangent = np.stack([-normals[:, 1], normals[:, 0]], axis=1)
        ends = np.stack([foot - 0.6 * half * tangent, foot + 0.6 * half * tangent], axis=1)
        pts = segments_3d(to_world(p_a, ends, S), Z["oca"] - 0.001)
        cols = np.empty(pts.shape, dtype=np.uint8)
        for row, s in enumerate(keep):
            base = COLORS["slack"] if active[s, m] else COLORS["forbidden"]
            cols[row] = _lighter(base, 0.35 + 0.45 * s / (n_steps - 1))
        return pts, cols
