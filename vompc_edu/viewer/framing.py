r"""Framing: the top-down camera that fits a box of the plane into the free part of a page.

The browser page is `width_px` x `height_px` with viser's GUI panel on its right
(`panel_px` wide) and its notifications (toasts) at the top left; the free part is the
page left of the panel and below a band of `top_px`. The camera looks straight down at
`(c_x, c_y, 0)` from altitude $a$ with vertical field of view $\phi$, so a metre spans

$$ \rho = \frac{h_{px} / 2}{a \tan(\phi / 2)} \quad [\mathrm{px/m}] $$

and the world point $(x, y)$ appears at pixel
$\big(w_{px}/2 + \rho (x - c_x),\; h_{px}/2 - \rho (y - c_y)\big)$. `fit_camera` picks the
largest $\rho$ (lowest camera) that fits the box with a margin, and the target that puts
the box's centre at the centre of the free part.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PANEL_PX", "TOAST_PX", "fit_camera", "union_bounds"]

PANEL_PX = 420.0
"""Width of viser's GUI panel (`control_width="large"`) [px]."""
TOAST_PX = 96.0
"""Height kept clear at the top of the page for a notification [px]."""
FILL = 0.94
"""Share of the free part's width and height the box fills."""


def union_bounds(*boxes) -> tuple[float, float, float, float]:
    """The smallest `(xmin, ymin, xmax, ymax)` holding every given box (`None` skipped)."""
    got = [b for b in boxes if b is not None]
    return (
        min(b[0] for b in got),
        min(b[1] for b in got),
        max(b[2] for b in got),
        max(b[3] for b in got),
    )


def fit_camera(
    bounds: tuple[float, float, float, float],
    width_px: float = 1280.0,
    height_px: float = 800.0,
    fov: float = 75.0 * math.pi / 180,
    *,
    panel_px: float = PANEL_PX,
    top_px: float = TOAST_PX,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera `(position, look_at)` [m] showing `bounds` in the free part of the page.

    The camera sits a hair south of its target so +x is right and +y up on screen.
    """
    xmin, ymin, xmax, ymax = (float(b) for b in bounds)
    panel_px = min(panel_px, 0.45 * width_px)
    top_px = min(top_px, 0.2 * height_px)
    free_w = max(width_px - panel_px, 0.3 * width_px)
    free_h = height_px - top_px
    tan_half = math.tan(fov / 2)
    # rho(a) = (h/2) / (a tan): the box fits when rho * size <= FILL * free size
    altitude = max(
        (xmax - xmin) * (height_px / 2) / (tan_half * FILL * free_w),
        (ymax - ymin) * (height_px / 2) / (tan_half * FILL * free_h),
        1.0,
    )
    rho = (height_px / 2) / (altitude * tan_half)
    fx, fy = free_w / 2, top_px + free_h / 2
    cx = (xmin + xmax) / 2 - (fx - width_px / 2) / rho
    cy = (ymin + ymax) / 2 + (fy - height_px / 2) / rho
    return np.array([cx, cy - 1e-3 * altitude, altitude]), np.array([cx, cy, 0.0])
