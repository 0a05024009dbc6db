r"""The velocity-space panel: the classic VO picture of the selected robot, beside the world.

The panel is a square of half-size $H$ [m] centred at $C$ in the plane, right of the world.
It shows the robot's velocity plane with axes $v_x$, $v_y$ [m/s]: a velocity $v$ is drawn at

$$ x(v) = C + K\, v \quad [\mathrm{m}], \qquad K = H / E, $$

with $E$ [m/s] the half-width of the velocity window (1.5 times the speed limit). In it:

* the speed circle $|v| = v_{max}$;
* per obstacle and neighbour $b$ the VO cone $v_b + VO(p_{rel})$ (eq. 11), the shape of
  `vompc_edu.geometry.TruncatedVO` through `drawing.vo_polygon`, filled in the source's
  colour;
* its OCA half-planes $n \cdot v \le c$ (eq. 13) from `StepResult.halfplanes`: the row of
  the first step bold in the source's colour (magenta when its slack is active) with its
  forbidden side shaded red, the rows of later steps faint;
* the preferred velocity (the tracking reference: the leader's velocity at $t + \Delta t$,
  which every slot shares) and the chosen velocity (the plan's velocity at step 1, the one
  the first rows constrain).

Everything is clipped to the window, so a far cone or a line never leaves the panel. As in
the world's overlay, cones that miss the speed disc and rows that allow all of it are
drawn only with *Unreachable cones, idle rows*.
Nodes (`m` a source of the selected robot):

```
/vspace                    the panel's frame (hidden with the checkbox)
/vspace/box, /vspace/axes, /vspace/ticks, /vspace/speed                 frame, axes
/vspace/title, /vspace/vx, /vspace/vy                                   labels
/vspace/vo/{m}             /fill, /edge of the cone of source m
/vspace/oca/{m}            /line (step 0, bold), /shade, /later (faint)
/vspace/preferred, /vspace/chosen, /vspace/chosen/arrow
```
"""

from __future__ import annotations

import math

import numpy as np

from vompc_edu.palette import ROLE_RGB
from vompc_edu.viewer.drawing import (
    VO_ARC_POINTS,
    fan_faces,
    halfplane_segment,
    polygon_distance,
    polyline_segments,
    segments_3d,
    unit_circle_segments,
    vo_polygon,
)

__all__ = [
    "VelocityPanel",
    "clip_polygon_to_box",
    "clip_segment_to_box",
    "panel_placement",
]

WINDOW_FACTOR = 1.5
"""Half-width of the velocity window in units of the speed limit."""
_FILL_VERTICES = VO_ARC_POINTS + 2 + 4
"""A cone polygon clipped by the box has at most this many vertices (one more per side)."""
_FILL_FACES = fan_faces(_FILL_VERTICES)
_SHADE_VERTICES = 8
"""A quad clipped by the box has at most eight vertices."""
_SHADE_FACES = fan_faces(_SHADE_VERTICES)
_CIRCLE = unit_circle_segments(64)
Z = 0.02
"""Height of the panel's layers [m]: above the grid."""


def panel_placement(
    bounds: tuple[float, float, float, float], gap: float = 1.0
) -> tuple[np.ndarray, float]:
    """Centre `C` [m] and half-size `H` [m] of the panel right of the world's `bounds`.

    `H` is 40 % of the world's height (at least 2 m), so the panel reads at the same zoom.
    """
    _, ymin, xmax, ymax = bounds
    half = max(0.4 * (ymax - ymin), 2.0)
    return np.array([xmax + gap + half, 0.5 * (ymin + ymax)]), half


def clip_polygon_to_box(poly, lo, hi) -> np.ndarray:
    """Convex polygon `(k, 2)` clipped to the box `lo <= p <= hi` (Sutherland-Hodgman)."""
    # plain floats: a few dozen vertices, where numpy's per-call cost would dominate
    out = [(float(x), float(y)) for x, y in np.asarray(poly, dtype=float).reshape(-1, 2)]
    for axis in (0, 1):
        for bound, sign in ((float(lo[axis]), 1.0), (float(hi[axis]), -1.0)):
            if not out:
                return np.zeros((0, 2))
            pts = []
            prev = out[-1]
            d_prev = sign * (prev[axis] - bound)  # >= 0 inside
            for cur in out:
                d_cur = sign * (cur[axis] - bound)
                if (d_prev >= 0) != (d_cur >= 0):
                    f = d_prev / (d_prev - d_cur)
                    pts.append((prev[0] + f * (cur[0] - prev[0]), prev[1] + f * (cur[1] - prev[1])))
                if d_cur >= 0:
                    pts.append(cur)
                prev, d_prev = cur, d_cur
            out = pts
    return np.array(out, dtype=float).reshape(-1, 2)


def clip_segment_to_box(a, b, lo, hi) -> np.ndarray | None:
    """The part `(2, 2)` of segment `a b` inside the box `lo <= p <= hi` (Liang-Barsky)."""
    a = np.asarray(a, dtype=float)
    d = np.asarray(b, dtype=float) - a
    t0, t1 = 0.0, 1.0
    for axis in (0, 1):
        for p, q in ((-d[axis], a[axis] - lo[axis]), (d[axis], hi[axis] - a[axis])):
            if p == 0.0:
                if q < 0.0:
                    return None
                continue
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
            if t0 > t1:
                return None
    return np.stack([a + t0 * d, a + t1 * d])


def _pad(poly: np.ndarray, count: int) -> np.ndarray:
    """`poly` with its last vertex repeated to `count` vertices (degenerate triangles)."""
    if poly.shape[0] >= count:
        return poly[:count]
    return np.vstack([poly, np.repeat(poly[-1:], count - poly.shape[0], axis=0)])


class VelocityPanel:
    """Draws the panel (see the module docstring) with the nodes of a `ViewerScene`."""

    def __init__(self, scene) -> None:
        self._scene = scene
        self.nodes = scene.nodes
        self.center = np.zeros(2)
        """`C` [m]."""
        self.half = 3.0
        """`H` [m]."""

    def place(self, center, half: float) -> None:
        """Put the panel at centre `center` [m] with half-size `half` [m]."""
        self.center = np.asarray(center, dtype=float).reshape(2)
        self.half = float(half)

    def bounds(self) -> tuple[float, float, float, float]:
        """`(xmin, ymin, xmax, ymax)` [m] the panel and its labels cover."""
        c, h = self.center, self.half
        return (c[0] - h - 0.6, c[1] - h - 0.8, c[0] + h + 0.2, c[1] + h + 0.8)

    def to_world(self, v, extent: float) -> np.ndarray:
        """Drawing point `C + K v` [m] of velocities `v` `(..., 2)` [m/s]."""
        return self.center + (self.half / extent) * np.asarray(v, dtype=float)

    def draw(self, frame, options, last_drawn: dict) -> None:
        """Draw the selected robot's velocity space of `frame`, or hide the panel."""
        nodes, sc = self.nodes, self._scene
        nodes.get("/vspace", sc._frame)
        n = frame.n_robots
        sel = min(max(options.selected, 0), max(n - 1, 0))
        ov = frame.overlays[sel] if n else None
        if not options.show_vspace or ov is None:
            nodes.set("/vspace", visible=False)
            return
        nodes.set("/vspace", visible=True)
        vmax = max(float(frame.vmax), 1e-3)
        E = WINDOW_FACTOR * vmax
        lo, hi = -E * np.ones(2), E * np.ones(2)
        w = lambda v: self.to_world(v, E)  # noqa: E731
        grey = ROLE_RGB["link"]
        corners = w(np.array([[-E, -E], [E, -E], [E, E], [-E, E], [-E, -E]]))
        nodes.get("/vspace/box", sc._lines((120, 120, 120), 1.2))
        nodes.set("/vspace/box", points=polyline_segments(corners, Z), visible=True)
        nodes.get("/vspace/axes", sc._lines((90, 90, 90), 1.4))
        axes = np.array([[[-E, 0.0], [E, 0.0]], [[0.0, -E], [0.0, E]]])
        nodes.set("/vspace/axes", points=segments_3d(w(axes), Z), visible=True)
        step = _tick_step(E)
        ticks = np.arange(-math.floor(E / step), math.floor(E / step) + 1) * step
        ticks = ticks[np.abs(ticks) > 1e-9]
        t = 0.03 * E
        zero = np.zeros_like(ticks)
        # short marks across each axis at every tick
        along_x = np.stack(
            [np.column_stack([ticks, zero - t]), np.column_stack([ticks, zero + t])], 1
        )
        along_y = np.stack(
            [np.column_stack([zero - t, ticks]), np.column_stack([zero + t, ticks])], 1
        )
        tick_v = np.concatenate([along_x, along_y])
        nodes.get("/vspace/ticks", sc._lines((90, 90, 90), 1.2))
        nodes.set("/vspace/ticks", points=segments_3d(w(tick_v), Z), visible=True)
        for name, text, at in (
            ("/vspace/vx", f"v_x [m/s] (ticks {step:g})", w([0.55 * E, -0.12 * E])),
            ("/vspace/vy", "v_y [m/s]", w([0.04 * E, 0.92 * E])),
            (
                "/vspace/title",
                f"velocity space of {frame.names[sel]} · |v| ≤ {vmax:.2f} m/s",
                w([-E, 1.04 * E]),
            ),
        ):
            nodes.get(name, sc._label(text))
            nodes.set(name, text=text, position=np.array([at[0], at[1], Z]), visible=True)
        nodes.get("/vspace/speed", sc._lines(grey, 1.6))
        R = self.half * vmax / E
        nodes.set(
            "/vspace/speed",
            points=_CIRCLE * np.array([R, R, 0.0]) + np.array([*self.center, Z]),
            visible=True,
        )
        v_b = ov.source_velocity()
        active = ov.active()
        for m in range(ov.n_sources):
            self._draw_source(frame, options, ov, m, v_b[m], active, E, lo, hi, last_drawn)
        sc._hide_indexed("/vspace/vo/", ov.n_sources)
        sc._hide_indexed("/vspace/oca/", ov.n_sources)
        pref = getattr(frame, "preferred_velocities", None)
        nodes.get("/vspace/preferred", sc._points(ROLE_RGB["leader"], 0.16))
        if pref is not None and np.all(np.isfinite(pref[sel])):
            p = w(np.clip(pref[sel], lo, hi))
            nodes.set(
                "/vspace/preferred",
                points=np.array([[p[0], p[1], Z + 0.004]], dtype=np.float32),
                visible=True,
            )
            last_drawn["/vspace/preferred"] = p
        else:
            nodes.set("/vspace/preferred", visible=False)
        chosen = np.clip(ov.planned_velocity, lo, hi)
        c = w(chosen)
        nodes.get("/vspace/chosen", sc._points(ROLE_RGB["chosen"], 0.14))
        nodes.set(
            "/vspace/chosen",
            points=np.array([[c[0], c[1], Z + 0.006]], dtype=np.float32),
            visible=True,
        )
        nodes.get("/vspace/chosen/arrow", sc._arrow(ROLE_RGB["chosen"], 0.018))
        sc._set_arrow("/vspace/chosen/arrow", self.center, c - self.center, Z + 0.005)
        last_drawn["/vspace/chosen"] = c

    def _draw_source(self, frame, options, ov, m, v_b, active, E, lo, hi, last_drawn) -> None:
        nodes, sc = self.nodes, self._scene
        kind = ov.sources[m][0]
        group, oca = f"/vspace/vo/{m}", f"/vspace/oca/{m}"
        nodes.get(group, sc._frame)
        nodes.get(oca, sc._frame)
        if kind == "robot" and not options.show_robot_vo:
            nodes.set(group, visible=False)
            nodes.set(oca, visible=False)
            return
        color = sc._source_color(ov.sources[m])
        w = lambda v: self.to_world(v, E)  # noqa: E731
        nodes.set(group, visible=True)
        # legs long enough to leave the window whatever the source's speed
        reach = 2.0 * E + float(np.hypot(*v_b))
        poly = vo_polygon(ov.p_rel[m], ov.radius[m], frame.tau, reach)
        vmax = float(frame.vmax)
        if (
            poly is not None
            and not options.show_unreachable
            and polygon_distance(v_b + poly, np.zeros(2)) > vmax
        ):
            poly = None  # as in the world's overlay: no reachable velocity in this cone
        clipped = None if poly is None else clip_polygon_to_box(v_b + poly, lo, hi)
        nodes.get(
            f"{group}/fill",
            sc._mesh(np.zeros((_FILL_VERTICES, 3)), _FILL_FACES, color, 0.22),
        )
        nodes.get(f"{group}/edge", sc._lines(color, 1.8))
        last_drawn[f"{group}/apex"] = w(v_b)
        if clipped is None or clipped.shape[0] < 3:
            nodes.set(f"{group}/fill", visible=False)
            nodes.set(f"{group}/edge", visible=False)
        else:
            world = w(clipped)
            verts = np.column_stack([_pad(world, _FILL_VERTICES), np.full(_FILL_VERTICES, Z)])
            nodes.set(f"{group}/fill", vertices=verts.astype(np.float32), color=color, visible=True)
            ring = np.vstack([world, world[:1]])
            nodes.set(f"{group}/edge", points=polyline_segments(ring, Z + 0.001), visible=True)
            last_drawn[f"{group}/fill"] = world
        nodes.set(oca, visible=True)
        hot = bool(active[0, m])
        # in the source's colour, as the world's overlay draws it (magenta: slack active)
        line_color = ROLE_RGB["slack"] if hot else tuple(round(0.75 * c) for c in color)
        nodes.get(f"{oca}/line", sc._lines(line_color, 3.5))
        nodes.get(
            f"{oca}/shade",
            sc._mesh(np.zeros((_SHADE_VERTICES, 3)), _SHADE_FACES, ROLE_RGB["forbidden"], 0.12),
        )
        faint = tuple(round(c + 0.55 * (255 - c)) for c in ROLE_RGB["forbidden"])
        nodes.get(f"{oca}/later", sc._lines(faint, 1.0))
        normal, offset = ov.normals[0, m], float(ov.offsets[0, m])
        # a row n.v <= c with c > v_max allows the whole speed disc: idle, not drawn by default
        binds = options.show_unreachable or offset <= vmax or hot
        end_a, end_b = halfplane_segment(normal, offset, np.zeros(2), 3.0 * E)
        seg = clip_segment_to_box(end_a, end_b, lo, hi)
        seg = seg if binds else None
        if seg is None:
            for part in ("line", "shade"):
                nodes.set(f"{oca}/{part}", visible=False)
        else:
            nodes.set(
                f"{oca}/line",
                points=segments_3d(w(seg)[None], Z + 0.002),
                colors=np.array(line_color, dtype=np.uint8),
                visible=True,
            )
            depth = 0.12 * E
            quad = np.stack([seg[0], seg[1], seg[1] + depth * normal, seg[0] + depth * normal])
            shade = clip_polygon_to_box(quad, lo, hi)
            if shade.shape[0] >= 3:
                verts = np.column_stack(
                    [w(_pad(shade, _SHADE_VERTICES)), np.full(_SHADE_VERTICES, Z - 0.001)]
                )
                nodes.set(
                    f"{oca}/shade",
                    vertices=verts.astype(np.float32),
                    color=ROLE_RGB["slack"] if hot else ROLE_RGB["forbidden"],
                    visible=True,
                )
            else:
                nodes.set(f"{oca}/shade", visible=False)
            last_drawn[f"{oca}/line"] = w(seg)
        later = []
        for s in range(1, ov.steps.size):
            if not (options.show_unreachable or ov.offsets[s, m] <= vmax or active[s, m]):
                continue
            end_a, end_b = halfplane_segment(
                ov.normals[s, m], float(ov.offsets[s, m]), np.zeros(2), 3.0 * E
            )
            clipped = clip_segment_to_box(end_a, end_b, lo, hi)
            if clipped is not None:
                later.append(w(clipped))
        if options.show_later and later:
            nodes.set(f"{oca}/later", points=segments_3d(np.array(later), Z), visible=True)
        else:
            nodes.set(f"{oca}/later", visible=False)


def _tick_step(extent: float) -> float:
    """A round tick spacing [m/s] giving two to five ticks per half-axis."""
    for step in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0):
        if extent / step <= 5:
            return step
    return 10.0 ** math.ceil(math.log10(extent / 5))
