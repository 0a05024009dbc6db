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
    from vompc_edu.viewer.options import add_arguments, serve

    parser = argparse.ArgumentParser(
        prog="apps/viewer.py", description="Interactive VO-MPC viewer (viser)."
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return serve(args)
    except ValueError as exc:  # InputError is a ValueError
        print(f"viewer: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
