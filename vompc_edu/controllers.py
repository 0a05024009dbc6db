"""The controller kinds a simulation, a study, the command line and the viewer can run.

Each kind names a factory with one signature, ``factory(model, settings, leader, **robot)``,
where ``robot`` holds what the simulator knows of one robot (``offset``, ``index``,
``neighbours``, ``neighbour_offsets``, ``safety_radius``, ``n_obstacles``, ``n_robots``),
and the settings the kind runs with, derived from the scenario's (`settings_for`). Every
controller then offers ``make_step(x0, t, obstacles, team)`` returning a
`vompc_edu.plans.StepResult`, plus ``reconfigure``, ``reset`` and ``plan``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from vompc_edu import checks
from vompc_edu.baselines import ORCAController, mpc_without_vo_settings
from vompc_edu.mpc import VOMPCController
from vompc_edu.settings import MPCSettings

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_KINDS",
    "ControllerKind",
    "check_kind",
    "make_controller",
    "settings_for",
]


def _same(settings: MPCSettings) -> MPCSettings:
    return settings


@dataclass(frozen=True)
class ControllerKind:
    """One entry of the registry: a name, its factory, and what it is in one line."""

    name: str
    factory: Callable[..., Any]
    """``factory(model, settings, leader, **robot)``: one robot's controller."""
    description: str
    settings: Callable[[MPCSettings], MPCSettings] = _same
    """The settings this kind runs with, from the scenario's."""


def _orca_formation(model: Any, settings: MPCSettings, leader: Any, **robot: Any) -> Any:
    return ORCAController(model, settings, leader, formation=True, **robot)


CONTROLLERS: Mapping[str, ControllerKind] = MappingProxyType(
    {
        kind.name: kind
        for kind in (
            ControllerKind(
                "vompc",
                VOMPCController,
                "the paper's VO-MPC: formation MPC with OCA rows along the horizon (eq. 14)",
            ),
            ControllerKind(
                "mpc",
                VOMPCController,
                "the formation MPC without OCA rows (the paper's scenario-1 controller)",
                mpc_without_vo_settings,
            ),
            ControllerKind(
                "orca",
                ORCAController,
                "ORCA's velocity selection and a one-step velocity tracker (traditional VO)",
            ),
            ControllerKind(
                "orca_formation",
                _orca_formation,
                "ORCA towards the point of VO-MPC's formation coupling (eqs. 5-6)",
            ),
        )
    }
)
"""Every controller kind by name, in the order the interfaces list them."""

CONTROLLER_KINDS: tuple[str, ...] = tuple(CONTROLLERS)
"""The names of `CONTROLLERS`, for choices in the command line and the viewer."""


def check_kind(kind: Any, field: str = "controller", *, source: str | None = None) -> str:
    """`kind` if it names a controller kind; otherwise an `InputError` listing them."""
    return checks.choice(kind, field, CONTROLLER_KINDS, source=source)


def settings_for(kind: str, settings: MPCSettings) -> MPCSettings:
    """The settings controller `kind` runs with when the scenario asks for `settings`."""
    return CONTROLLERS[check_kind(kind)].settings(settings)


def make_controller(kind: str, model: Any, settings: MPCSettings, leader: Any, **robot: Any) -> Any:
    """One robot's controller of `kind`, with the settings that kind runs with."""
    entry = CONTROLLERS[check_kind(kind)]
    return entry.factory(model, entry.settings(settings), leader, **robot)
