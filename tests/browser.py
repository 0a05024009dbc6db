"""What the browser tests share: skipping without chromium or playwright, and the browser.

A browser test module calls `require_chromium()` at import (it skips the module when
Debian chromium or playwright is missing) and takes the `browser` fixture of
`tests/conftest.py`, one headless chromium per module (`vompc_edu.viewer.headless`).
"""

from __future__ import annotations

import pytest

from vompc_edu.viewer.headless import CHROMIUM, RENDERING, launch_chromium

__all__ = ["CHROMIUM", "RENDERING", "launch_chromium", "require_chromium"]


def require_chromium():
    """Skip the calling module without chromium or playwright; playwright's `sync_api`."""
    if not CHROMIUM.exists():
        pytest.skip(
            f"Debian chromium is missing at {CHROMIUM} (scripts/ensure-chromium.sh, run by "
            "`make test`, installs it)",
            allow_module_level=True,
        )
    return pytest.importorskip("playwright.sync_api")
