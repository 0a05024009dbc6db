r"""Scenarios: robots, obstacles, virtual leader and controller settings, read from TOML.

A scenario file (format: `docs/scenario-format.md`) is read with the standard library's
`tomllib`, checked field by field and turned into frozen dataclasses: `Scenario` holding a
`ModelSpec`, the `MPCSettings`, a `LeaderPath`, `RobotSpec`s and `ObstacleSpec`s.
`Scenario.to_toml()` writes it back (with `tomli_w`), and
`scenario_from_toml(s.to_toml()) == s`.

Every malformed input raises `ScenarioError` (the package's one input error,
`vompc_edu.checks.InputError`, a `ValueError`) whose message is one line
`"{source}: {field}: {what is wrong}"`, for example
`paper.toml: robots[1].radius: must be positive, got -0.1`.

The package has three rooms: `specs` (the records and their checks), `reader` (scenario
files and the packaged scenarios) and `resources` (TOML reading and writing and the
packaged-file lookup, shared with the studies of `vompc_edu.sweep`).
"""

from vompc_edu.checks import BOUNDS, MAX_NAME_LENGTH, field_path

from .reader import (
    PACKAGED_SCENARIOS,
    check_model,
    list_scenarios,
    load_scenario,
    packaged_scenario_path,
    scenario_from_dict,
    scenario_from_toml,
)
from .resources import MAX_FILE_BYTES, parse_toml_text, read_toml_file, toml_dumps
from .specs import ModelSpec, ObstacleSpec, RobotSpec, Scenario, ScenarioError

__all__ = [
    "MAX_COORDINATE",
    "MAX_DURATION",
    "MAX_FILE_BYTES",
    "MAX_HORIZON",
    "MAX_NAME_LENGTH",
    "MAX_OBSTACLES",
    "MAX_ROBOTS",
    "MAX_SPEED",
    "MIN_LENGTH",
    "PACKAGED_SCENARIOS",
    "ModelSpec",
    "ObstacleSpec",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "check_model",
    "field_path",
    "list_scenarios",
    "load_scenario",
    "packaged_scenario_path",
    "parse_toml_text",
    "read_toml_file",
    "scenario_from_dict",
    "scenario_from_toml",
    "toml_dumps",
]

# names of the bounds of `vompc_edu.checks.BOUNDS`, kept for the callers that import them here
MAX_COORDINATE = BOUNDS["coordinate"].high
"""Largest accepted magnitude of a position or offset [m]."""
MIN_LENGTH = BOUNDS["length"].low
"""Smallest accepted radius, circle radius or wavelength [m]."""
MAX_SPEED = BOUNDS["speed"].high
"""Largest accepted speed of a robot, obstacle or leader component [m/s]."""
MAX_DURATION = BOUNDS["duration"].high
"""Largest accepted duration, control period, VO horizon or time limit [s]."""
MAX_HORIZON = int(BOUNDS["horizon"].high)
"""Largest accepted number of prediction steps."""
MAX_ROBOTS = int(BOUNDS["robots"].high)
"""Largest accepted number of robots."""
MAX_OBSTACLES = int(BOUNDS["obstacles"].high)
"""Largest accepted number of obstacles."""
