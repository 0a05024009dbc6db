"""Where the viewer's cameras look: the scene's bounds, framed beside the GUI panel.

`world_bounds` is the box of the robots, the obstacles and the leader's path;
`camera_pose` frames a box for one page (`vompc_edu.viewer.framing.fit_camera`, with the
page's size and field of view once it has reported its camera); `place_camera` moves a
page's camera there.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from vompc_edu.viewer.framing import fit_camera

__all__ = ["DEFAULT_PAGE", "camera_pose", "place_camera", "world_bounds"]

DEFAULT_PAGE = (1280.0, 800.0, 75.0 * math.pi / 180)
"""`(width [px], height [px], vertical field of view [rad])` of a page that has not yet
reported its camera."""


def _reported(client) -> tuple[float, float, float] | None:
    """The page's `(width, height, fov)`, or `None` before its first camera message.

    viser's camera properties assert that a camera message has arrived.
    """
    try:
        cam = client.camera
        width, height, fov = cam.image_width, cam.image_height, cam.fov
    except AssertionError:
        return None
    if not width or not height:
        return DEFAULT_PAGE[0], DEFAULT_PAGE[1], float(fov)
    return float(width), float(height), float(fov)


def camera_pose(client, bounds) -> tuple[np.ndarray, np.ndarray]:
    """Top-down camera `(position, look_at)` [m] fitting `bounds` `(xmin, ymin, xmax, ymax)`.

    For `client`'s page size and field of view when it has reported its camera, else for
    `DEFAULT_PAGE` (also for `client=None`).
    """
    page = None if client is None else _reported(client)
    width_px, height_px, fov = DEFAULT_PAGE if page is None else page
    return fit_camera(bounds, width_px, height_px, fov)


def place_camera(client, position, look_at) -> None:
    """Move `client`'s camera; a page that left meanwhile is no error."""
    with warnings.catch_warnings():
        # it may leave between a check and the message: viser then drops it
        warnings.filterwarnings("ignore", "Queued a .* on a closed connection")
        client.camera.position = position
        client.camera.look_at = look_at


def world_bounds(scenario, leader_path, frame=None, margin: float = 1.0):
    """`(xmin, ymin, xmax, ymax)` [m] of the robots, the obstacles and the leader's path.

    The robots' and obstacles' start in `scenario`, or their positions in `frame`.
    """
    if frame is not None:
        pts = [frame.positions, frame.obstacle_positions]
    else:
        pts = [np.array([r.position for r in scenario.robots], dtype=float)]
        if scenario.obstacles:
            pts.append(np.array([o.position for o in scenario.obstacles], dtype=float))
    pts.append(np.asarray(leader_path, dtype=float))
    allp = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts])
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
