"""Headless Debian chromium for pictures of the viewer: the flags, the launch, a wait.

The browser tests and `scripts/viewer_screenshot.py` open pages in the same chromium the
same way (driven by playwright, which the `dev` extra installs). The module imports
neither viser nor playwright.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "RENDERING", "launch_chromium"]

CHROMIUM = Path("/usr/bin/chromium")
"""Debian's chromium (`scripts/ensure-chromium.sh` installs it)."""

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Headless, software rendering, and no traffic of chromium's own (updates, sync, QUIC)."""

RENDERING = """() => new Promise(done => {
  let last = performance.now(), good = 0;
  const start = last;
  function frame() {
    const now = performance.now();
    good = now - last < 100 ? good + 1 : 0;
    last = now;
    if (good >= 10 || now - start > 30000) done(good >= 10); else requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})"""
"""Resolves to `true` once ten frames in a row took under 100 ms each (the scene is drawn),
to `false` after 30 s without."""


def launch_chromium(playwright, executable: str | Path = CHROMIUM):
    """`playwright.chromium.launch` of `executable` with `CHROMIUM_ARGS`: a browser."""
    return playwright.chromium.launch(executable_path=str(executable), args=list(CHROMIUM_ARGS))
