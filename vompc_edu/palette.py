"""One palette for every picture of a run: the viewer's scene and the matplotlib figures.

Robot `i` has the colour `robot_rgb(i)` everywhere (its body, path, horizon and plot
curves); obstacle `j` has `obstacle_rgb(j)` (its disc and its VO cone). Orange and red are
kept out of the robots' colours: orange is the first obstacle's, red marks what is
forbidden (the safety circles, the forbidden side of an OCA half-plane) and magenta a row
whose slack is active. `LEGEND` says what each colour and line means, in the words both the
viewer's legend and the documentation use.
"""

from __future__ import annotations

__all__ = [
    "LEGEND",
    "OBSTACLE_RGB",
    "ROBOT_RGB",
    "ROLE_RGB",
    "hex_color",
    "legend_rgb",
    "obstacle_hex",
    "obstacle_rgb",
    "robot_hex",
    "robot_rgb",
]

RGB = tuple[int, int, int]

ROBOT_RGB: tuple[RGB, ...] = (
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
    (23, 190, 207),
    (188, 189, 34),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)
"""Robot colours (tab10 without orange and red), cycled for larger teams."""

OBSTACLE_RGB: tuple[RGB, ...] = (
    (255, 127, 14),
    (166, 118, 29),
    (230, 171, 2),
    (217, 95, 2),
    (120, 60, 20),
    (191, 129, 45),
)
"""Obstacle colours (oranges and browns, none a robot's), cycled; an obstacle's VO cone
has its colour."""

ROLE_RGB: dict[str, RGB] = {
    "safety": (214, 39, 40),
    "forbidden": (214, 39, 40),
    "slack": (227, 26, 196),
    "escape": (20, 20, 20),
    "leader": (120, 120, 120),
    "link": (170, 170, 170),
    "grid": (200, 200, 200),
    "chosen": (0, 0, 0),
}
"""Colours that mean a role rather than a body."""


def robot_rgb(i: int) -> RGB:
    """Colour of robot `i` as 0-255 RGB (cycled)."""
    return ROBOT_RGB[i % len(ROBOT_RGB)]


def obstacle_rgb(j: int) -> RGB:
    """Colour of obstacle `j` as 0-255 RGB (cycled)."""
    return OBSTACLE_RGB[j % len(OBSTACLE_RGB)]


def hex_color(rgb: RGB) -> str:
    """`#rrggbb` of a 0-255 RGB colour (what matplotlib and HTML take)."""
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def robot_hex(i: int) -> str:
    """Colour of robot `i` as `#rrggbb`."""
    return hex_color(robot_rgb(i))


def obstacle_hex(j: int) -> str:
    """Colour of obstacle `j` as `#rrggbb`."""
    return hex_color(obstacle_rgb(j))


LEGEND: tuple[tuple[str, str, str], ...] = (
    ("robots", "disc", "robot i: body, velocity arrow, trail, predicted horizon, slot circle"),
    ("obstacles", "disc", "obstacle j: disc, velocity arrow, trail"),
    ("safety", "circle", "safety circle: obstacle radius plus the selected robot's radius"),
    ("obstacles", "cone", "VO cone v_b + VO (eq. 11), in its source's colour"),
    ("obstacles", "line", "OCA half-plane n·v <= c (eq. 13), in its source's colour"),
    ("forbidden", "shade", "forbidden side n·v > c of a half-plane; faint lines: later steps"),
    ("slack", "line", "a row whose slack is active: the QP could not keep it"),
    ("escape", "arrow", "escape vector u (eq. 12), from the robot's velocity"),
    ("chosen", "dot", "chosen velocity: the plan's velocity at step 1"),
    ("leader", "line", "virtual leader's path and position"),
    ("link", "line", "formation links between neighbours"),
)
"""`(colour key, mark, meaning)`: a colour key is `"robots"`, `"obstacles"` (the palette's
first colour stands for all) or a key of `ROLE_RGB`."""


def legend_rgb(key: str) -> RGB:
    """The colour a `LEGEND` entry shows."""
    if key == "robots":
        return ROBOT_RGB[0]
    if key == "obstacles":
        return OBSTACLE_RGB[0]
    return ROLE_RGB[key]
