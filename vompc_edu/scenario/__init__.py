"""Scenarios: robots, obstacles, virtual leader and controller settings, read from TOML."""

from .specs import *  # noqa: F403
from .specs import __all__  # noqa: F401
