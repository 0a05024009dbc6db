"""Open the interactive VO-MPC viewer in the browser (the same as `vompc viewer`).

    python apps/viewer.py [SCENARIO_OR_FILE] [--host 127.0.0.1] [--port 8080]
                          [--controller vompc|mpc|orca|orca_formation]
                          [--mode shared|present|sandbox] [--max-sandboxes N]

Binds 127.0.0.1 by default; any other host exposes the viewer without a login (a warning
is printed). Stop with Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments and serve the viewer until Ctrl-C; return the exit code."""
    from vompc_edu.controllers import CONTROLLER_KINDS

    parser = argparse.ArgumentParser(
        prog="apps/viewer.py", description="Interactive VO-MPC viewer (viser)."
    )
    parser.add_argument("scenario", nargs="?", default="paper_obstacles")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8080)
    parser.add_argument("--controller", default="vompc", choices=CONTROLLER_KINDS)
    parser.add_argument("--mode", default="shared", choices=("shared", "present", "sandbox"))
    parser.add_argument("--max-sandboxes", type=int, default=8)
    args = parser.parse_args(argv)

    from vompc_edu.viewer import run_viewer

    try:
        return run_viewer(
            args.scenario,
            host=args.host,
            port=args.port,
            controller=args.controller,
            mode=args.mode,
            max_sandboxes=args.max_sandboxes,
        )
    except ValueError as exc:  # ScenarioError is a ValueError
        print(f"viewer: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
