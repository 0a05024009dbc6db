r"""Reading scenario files (format: `docs/scenario-format.md`) into `Scenario` records.

A file is read with the standard library's `tomllib` (`vompc_edu.scenario.resources`), its
tables' keys are checked here, and their values by the records' own constructors; every
error is re-rooted under the entry it came from and names the file:
``paper.toml: robots[1].radius: must be positive, got -0.1``. A read scenario's model is then
built once, with every robot's initial state, so that a scenario that loads also runs.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import InputError, one_line, within
from vompc_edu.formation import LEADER_KINDS, LeaderPath, make_leader
from vompc_edu.models import MODELS, make_model
from vompc_edu.settings import CostWeights, MPCSettings

from .resources import Packaged, is_path, parse_toml_text, read_toml_file
from .specs import ModelSpec, ObstacleSpec, RobotSpec, Scenario

__all__ = [
    "PACKAGED_SCENARIOS",
    "list_scenarios",
    "load_scenario",
    "packaged_scenario_path",
    "scenario_from_dict",
    "scenario_from_toml",
]

PACKAGED_SCENARIOS = Packaged("scenarios", "scenario", "scenario")
"""The scenario files shipped in ``vompc_edu/scenarios``."""

_TOP_KEYS = ("scenario", "model", "mpc", "leader", "robots", "obstacles")
_MPC_KEYS = tuple(MPCSettings.__dataclass_fields__)
_WEIGHT_KEYS = tuple(CostWeights.__dataclass_fields__)


def _error_text(exc: BaseException) -> str:
    return one_line(exc) or type(exc).__name__


def _read_model(value: Any) -> ModelSpec:
    table = checks.table(value, "model")
    checks.keys(table, "model", ("name", "params"), ("name",))
    with within("model"):
        name = checks.choice(table["name"], "name", list(MODELS))
        return ModelSpec(name, checks.table(table.get("params", {}), "params"))


def _read_mpc(value: Any) -> MPCSettings:
    table = checks.table(value, "mpc")
    checks.keys(table, "mpc", _MPC_KEYS)
    if "weights" in table:
        weights = checks.table(table["weights"], "mpc.weights")
        checks.keys(weights, "mpc.weights", _WEIGHT_KEYS)
        with within("mpc"):
            table["weights"] = CostWeights(**weights)
    with within("mpc"):
        return MPCSettings(**table)


def _read_leader(value: Any) -> LeaderPath:
    table = checks.table(value, "leader")
    if "kind" not in table:
        raise InputError("leader.kind", f"missing required key (one of: {', '.join(LEADER_KINDS)})")
    kind = checks.choice(table["kind"], "leader.kind", list(LEADER_KINDS))
    cls = LEADER_KINDS[kind]
    required = [p for p in cls.parameters if p not in cls.defaults]
    checks.keys(table, "leader", ("kind", *cls.parameters), required)
    with within("leader"):
        return make_leader(kind, **{k: v for k, v in table.items() if k != "kind"})


def check_model(scenario: Scenario) -> None:
    """Build the scenario's model and every robot's initial state, and integrate the first guess.

    The controller's first guess is a zero-input rollout over the horizon; it must stay
    finite. RK4 at the control period is only conditionally stable: an initial speed far
    above the model's top speed (an ASR at 26 m/s, its top speed 0.47 m/s, with its quadratic
    drag) makes it diverge, and the run could not take a single step.

    Raises
    ------
    InputError
        Naming ``model.params`` or the robot whose state fails.
    """
    source = scenario.source
    name, params = scenario.model.name, dict(scenario.model.params)
    try:
        model = make_model(name, **params)
    except InputError as exc:
        raise exc.within("model.params").from_source(source) from None
    except (ValueError, TypeError) as exc:
        raise InputError(_failing_param(name, params), _error_text(exc), source) from None
    mpc = scenario.mpc
    for k, robot in enumerate(scenario.robots):
        try:
            state = model.make_state(robot.position, robot.velocity, robot.heading)
        except ValueError as exc:
            raise InputError(f"robots[{k}]", _error_text(exc), source) from None
        try:
            model.rollout(state, np.zeros((mpc.horizon, model.nu)), mpc.dt, mpc.substeps or None)
        except ValueError as exc:
            speed = float(np.hypot(*robot.velocity))
            raise InputError(
                f"robots[{k}].velocity",
                f"the {scenario.model.name} model cannot be integrated from this state at "
                f"dt = {mpc.dt:g} s, speed {speed:.3g} m/s (the model's top speed is "
                f"{model.max_speed():.3g} m/s): {_error_text(exc)}",
                source,
            ) from None


def _failing_param(name: str, params: Mapping[str, Any]) -> str:
    """The field of the model parameter that fails on its own, or ``model.params``.

    A model that reports bad parameters in a plain `ValueError` names no field; building the
    model with each parameter alone finds the one at fault.
    """
    for key, value in params.items():
        try:
            make_model(name, **{key: value})
        except (ValueError, TypeError):
            return checks.field_path("model.params", key)
    return "model.params"


def _scenario_from_dict(data: Any, source: str) -> Scenario:
    top = checks.table(data, None)
    checks.keys(top, None, _TOP_KEYS, ("scenario", "model", "leader", "robots"))
    meta = checks.table(top["scenario"], "scenario")
    checks.keys(meta, "scenario", ("name", "description", "duration"), ("name", "duration"))
    robots = []
    for k, table in enumerate(checks.tables(top["robots"], "robots", "robots")):
        with within(f"robots[{k}]"):
            robots.append(RobotSpec.from_table(table))
    obstacles = []
    for k, table in enumerate(checks.tables(top.get("obstacles", []), "obstacles", "obstacles")):
        with within(f"obstacles[{k}]"):
            obstacles.append(ObstacleSpec.from_table(table, k))
    scenario = Scenario(
        name=meta["name"],
        description=meta.get("description", ""),
        duration=meta["duration"],
        model=_read_model(top["model"]),
        mpc=_read_mpc(top.get("mpc", {})),
        leader=_read_leader(top["leader"]),
        robots=tuple(robots),
        obstacles=tuple(obstacles),
        source=source,
    )
    check_model(scenario)
    return scenario


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML mapping (as `tomllib` returns it) into a `Scenario`.

    Raises
    ------
    InputError
        For any malformed input, with `source` and the field path in its one-line message.
    """
    source = one_line(source) or "<dict>"
    try:
        with within(None, source):
            return _scenario_from_dict(data, source)
    except InputError:
        raise
    except RecursionError:
        raise InputError(None, "input is nested too deeply", source) from None
    except Exception as exc:  # a safety net: malformed input must never surface as a traceback
        raise InputError(
            None, f"internal error while validating ({type(exc).__name__}: {exc})", source
        ) from exc


def scenario_from_toml(text: str | bytes, source: str = "<upload>") -> Scenario:
    """Parse and validate TOML text (str, or bytes that must be UTF-8).

    Raises
    ------
    InputError
        For text that is not UTF-8, too large, not valid TOML or not a valid scenario.
    """
    source = one_line(source) or "<upload>"
    return scenario_from_dict(parse_toml_text(text, source), source)


def packaged_scenario_path(name: str) -> Path:
    """Path of the packaged scenario file `name` (the file's stem, e.g. ``"paper_obstacles"``).

    Raises
    ------
    InputError
        When no packaged scenario has this name (the message lists the packaged ones).
    """
    return PACKAGED_SCENARIOS.path(name)


def list_scenarios() -> list[tuple[str, str]]:
    """Return ``(name, description)`` of every packaged scenario, sorted by name."""
    return PACKAGED_SCENARIOS.listing()


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a packaged scenario by name (``"paper_obstacles"``) or a ``.toml`` file by path.

    A string is read as a path when it ends in ``.toml`` or contains a path separator, and
    as a packaged name otherwise. Messages name the file as given (packaged ones by their
    file name).

    Raises
    ------
    InputError
        For an unknown name, an unreadable file or an invalid scenario.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise InputError(
            None, f"expected a scenario name or path, got {type(name_or_path).__name__}"
        )
    if is_path(name_or_path):
        source = os.fspath(name_or_path)
        return scenario_from_toml(read_toml_file(Path(source), source), source)
    assert isinstance(name_or_path, str), "is_path is true for every PathLike"
    raw = PACKAGED_SCENARIOS.read_bytes(name_or_path)
    return scenario_from_toml(raw, f"{name_or_path}.toml")
