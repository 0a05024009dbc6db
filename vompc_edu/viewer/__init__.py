"""The interactive browser viewer of vompc-edu, built on viser.

`run_viewer` serves it (what `vompc viewer` and `apps/viewer.py` call, through
`options.serve`); `ViewerApp` is the app itself, importable and driven without a browser by
the tests; `make_server` creates a viser server bound to 127.0.0.1 with share links
disabled; `SessionHub` serves the `shared`, `present` and `sandbox` modes and `ViewerLoop`
ticks a session or a hub. The core library never imports this subpackage.

The package is organised in rooms of one idea each:

```
app.py            ViewerApp: the tick, the dispatch of fields and actions, loading
gui.py            the GUI panel, the tables of its fields (FIELDS) and actions (ACTIONS),
                  and writing the session's state into it
edits.py          what an edited field does once read (the FIELDS' apply methods)
actions.py        what a queued action does (the ACTIONS' handlers), and the exports
limits.py         what the viewer accepts: the bounds of its fields, the size of a session
jobs.py           the library work: a session's first step, re-solves on one worker thread
history.py        what is remembered of a run: overlays, names, trails, collisions, series
readouts.py       the readout table, the status line and the live plots
camera.py         the cameras: the scene's bounds, framed beside the GUI panel
framing.py        fitting a box to a page beside the GUI panel
scene.py          the scene nodes, created once and updated in place
drawing.py        the geometry of the overlays (cones, half-planes, discs)
vspace.py         the velocity-space panel
legend.py         the legend
sessions.py       who edits what: the shared, present and sandbox modes
loop.py           the loop thread
server.py         make_server, start_viewer, run_viewer
options.py        the command-line arguments shared by `vompc viewer` and apps/viewer.py
headless.py       headless chromium as the browser tests and the screenshot script open it
_viser_compat.py  every use of viser internals, with a version check
```

Names are imported on first use, so `vompc_edu.viewer.options` builds a parser without
importing viser.
"""

from __future__ import annotations

import importlib

__all__ = [
    "MODES",
    "Frame",
    "HubLoop",
    "SessionHub",
    "ViewOptions",
    "ViewerApp",
    "ViewerLoop",
    "ViewerScene",
    "exposure_warning",
    "make_server",
    "run_viewer",
    "start_viewer",
]

_WHERE = {
    "MODES": "options",
    "Frame": "scene",
    "HubLoop": "loop",
    "SessionHub": "sessions",
    "ViewOptions": "scene",
    "ViewerApp": "app",
    "ViewerLoop": "loop",
    "ViewerScene": "scene",
    "exposure_warning": "server",
    "make_server": "server",
    "run_viewer": "server",
    "start_viewer": "server",
}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
