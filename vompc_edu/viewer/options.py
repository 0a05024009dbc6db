"""How the viewer is started from a command line: `vompc viewer` and `apps/viewer.py`.

`add_arguments` adds the viewer's arguments to a parser and `serve` starts the viewer with
the parsed ones, so both commands take the same arguments and start the same viewer. This
module imports neither viser nor the rest of the viewer, so a parser is built without them.
"""

from __future__ import annotations

import argparse

from vompc_edu import checks

__all__ = ["DEFAULT_MAX_SANDBOXES", "MODES", "add_arguments", "serve"]

MODES = ("shared", "present", "sandbox")
"""The viewer's modes (`shared` is the default)."""
DEFAULT_MAX_SANDBOXES = 8
"""Most sandboxes at once by default."""


def _integer(field: str, bound: str | None = None, minimum: int | None = None):
    return checks.command_line_type(
        int, lambda value: checks.integer(value, field, bound, minimum=minimum), "an integer"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the viewer's arguments to `parser`.

    A scenario, `--host`, `--port`, `--controller`, `--mode` and `--max-sandboxes`.
    """
    from vompc_edu.controllers import CONTROLLER_KINDS

    parser.add_argument("scenario", nargs="?", default="paper_obstacles")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind; anything but 127.0.0.1 exposes the viewer",
    )
    parser.add_argument("--port", type=_integer("port", "port"), default=8080)
    parser.add_argument("--controller", default="vompc", choices=CONTROLLER_KINDS)
    parser.add_argument(
        "--mode",
        default="shared",
        choices=MODES,
        help="shared: every page edits one session; present: a passcode makes a presenter, "
        "the rest watch; sandbox: a session per page",
    )
    parser.add_argument(
        "--max-sandboxes",
        type=_integer("max sandboxes", minimum=1),
        default=DEFAULT_MAX_SANDBOXES,
        help="most sandboxes at once (sandbox mode)",
    )


def serve(args: argparse.Namespace) -> int:
    """Serve the viewer with the parsed `args` until Ctrl-C (`run_viewer`); the exit code."""
    from vompc_edu.viewer.server import run_viewer

    return run_viewer(
        args.scenario,
        host=args.host,
        port=args.port,
        controller=args.controller,
        mode=args.mode,
        max_sandboxes=args.max_sandboxes,
    )
