"""The viewer's legend: what every colour and line of the scene means, as GUI HTML.

The entries are `vompc_edu.palette.LEGEND`, the colours the palette's, so the legend, the
scene and the matplotlib figures cannot disagree. The velocity-space panel's own marks
are listed after them when the panel is shown.
"""

from __future__ import annotations

import html

from vompc_edu.palette import LEGEND, hex_color, legend_rgb, robot_hex

__all__ = ["VSPACE_LEGEND", "legend_html"]

VSPACE_LEGEND: tuple[tuple[str, str, str], ...] = (
    ("link", "circle", "velocity-space panel: axes v_x, v_y [m/s], speed circle |v| <= v_max"),
    ("obstacles", "line", "panel: OCA rows, the first bold, later steps faint red"),
    ("leader", "dot", "panel: preferred velocity (hollow grey: towards the slot)"),
)
"""Marks of the velocity-space panel (`vompc_edu.viewer.vspace`)."""

_MARKS = {
    "disc": "border-radius:50%",
    "circle": "border-radius:50%;background:none!important;border:2px solid {c}",
    "cone": "clip-path:polygon(0 50%,100% 0,100% 100%);opacity:0.6",
    "line": "height:3px;margin:5px 0",
    "shade": "opacity:0.35",
    "arrow": "height:2px;margin:6px 0",
    "dot": "border-radius:50%;width:8px;height:8px;margin:3px",
}


def _swatch(key: str, mark: str) -> str:
    c = hex_color(legend_rgb(key))
    style = _MARKS.get(mark, "").format(c=c)
    return (
        f'<span style="display:inline-block;width:14px;height:14px;background:{c};'
        f'{style};vertical-align:middle"></span>'
    )


def legend_html(names: tuple[str, ...] = (), *, vspace: bool = False) -> str:
    """HTML of the legend; `names` of the robots get their own colours (first eight)."""
    rows = [
        f"<tr><td>{_swatch(key, mark)}</td><td>{html.escape(text)}</td></tr>"
        for key, mark, text in (*LEGEND, *(VSPACE_LEGEND if vspace else ()))
    ]
    team = "".join(
        f'<span style="color:{robot_hex(i)};font-weight:600;margin-right:6px">'
        f"{html.escape(name)}</span>"
        for i, name in enumerate(names[:8])
    )
    more = f" … (+{len(names) - 8})" if len(names) > 8 else ""
    return (
        '<div style="font-size:0.8em;line-height:1.25">'
        + (f"<div>{team}{more}</div>" if team else "")
        + '<table style="border-spacing:4px 1px">'
        + "".join(rows)
        + "</table></div>"
    )
