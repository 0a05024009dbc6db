"""The interactive browser viewer of vompc-edu, built on viser.

`run_viewer` serves it (what `vompc viewer` and `apps/viewer.py` call); `ViewerApp` is the
app itself, importable and driven without a browser by the tests; `make_server` creates a
viser server bound to 127.0.0.1 with share links disabled; `SessionHub` serves the
`shared`, `present` and `sandbox` modes. The core library never imports
this subpackage.
"""

from vompc_edu.viewer.app import ViewerApp
from vompc_edu.viewer.scene import Frame, ViewerScene, ViewOptions
from vompc_edu.viewer.server import ViewerLoop, exposure_warning, make_server, run_viewer
from vompc_edu.viewer.sessions import MODES, HubLoop, SessionHub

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
]
