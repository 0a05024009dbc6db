"""vompc-edu: velocity obstacles inside distributed model predictive formation control.

The package follows the seed paper "Dynamic Obstacles Avoiding Method of Formation
Tracking Control for Amphibious Spherical Robots": each robot solves a convex QP whose
cost tracks a virtual leader in formation (eqs. 4-8) and whose linear constraints keep
its predicted velocity out of every velocity obstacle (eqs. 10-14).

The names below are the public face; each lives in the module named in `_PUBLIC` and is
imported on first use, so ``import vompc_edu`` (and the ``vompc`` command) stays quick::

    from vompc_edu import load_scenario, Simulation, compute_metrics

    scenario = load_scenario("paper_obstacles")
    log = Simulation(scenario).run()
    print(compute_metrics(log).min_obstacle_clearance)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_PUBLIC: dict[str, str] = {
    # scenarios and studies
    "load_scenario": "vompc_edu.scenario",
    "list_scenarios": "vompc_edu.scenario",
    "scenario_from_toml": "vompc_edu.scenario",
    "Scenario": "vompc_edu.scenario",
    "load_spec": "vompc_edu.sweep",
    "run_sweep": "vompc_edu.sweep",
    "read_results": "vompc_edu.sweep",
    "make_report": "vompc_edu.report",
    # closed loop
    "Simulation": "vompc_edu.sim",
    "SimLog": "vompc_edu.sim",
    "run_scenario": "vompc_edu.sim",
    "compute_metrics": "vompc_edu.metrics",
    "closed_loop_cost": "vompc_edu.metrics",
    "Metrics": "vompc_edu.metrics",
    # controllers and their settings
    "VOMPCController": "vompc_edu.mpc",
    "ORCAController": "vompc_edu.baselines",
    "Obstacles": "vompc_edu.plans",
    "TeamPlan": "vompc_edu.plans",
    "StepResult": "vompc_edu.plans",
    "MPCSettings": "vompc_edu.settings",
    "CostWeights": "vompc_edu.settings",
    # models and formation
    "make_model": "vompc_edu.models",
    "RobotModel": "vompc_edu.models",
    "ASRModel": "vompc_edu.models",
    "DoubleIntegrator": "vompc_edu.models",
    "Formation": "vompc_edu.formation",
    "make_leader": "vompc_edu.formation",
    # velocity-obstacle geometry
    "TruncatedVO": "vompc_edu.geometry",
    "HalfPlane": "vompc_edu.halfplane",
    "oca_rows": "vompc_edu.geometry",
    "oca_halfplane": "vompc_edu.geometry",
    # solvers
    "make_solver": "vompc_edu.backends",
    "available_solvers": "vompc_edu.backends",
    "solver_table": "vompc_edu.backends",
    # input errors
    "InputError": "vompc_edu.checks",
    "CONTROLLERS": "vompc_edu.controllers",
    "make_controller": "vompc_edu.controllers",
}

__all__ = [
    "CONTROLLERS",
    "ASRModel",
    "CostWeights",
    "DoubleIntegrator",
    "Formation",
    "HalfPlane",
    "InputError",
    "MPCSettings",
    "Metrics",
    "ORCAController",
    "Obstacles",
    "RobotModel",
    "Scenario",
    "SimLog",
    "Simulation",
    "StepResult",
    "TeamPlan",
    "TruncatedVO",
    "VOMPCController",
    "__version__",
    "available_solvers",
    "closed_loop_cost",
    "compute_metrics",
    "list_scenarios",
    "load_scenario",
    "load_spec",
    "make_controller",
    "make_leader",
    "make_model",
    "make_report",
    "make_solver",
    "oca_halfplane",
    "oca_rows",
    "read_results",
    "run_scenario",
    "run_sweep",
    "scenario_from_toml",
    "solver_table",
]

if TYPE_CHECKING:
    from vompc_edu.backends import available_solvers, make_solver, solver_table
    from vompc_edu.baselines import ORCAController
    from vompc_edu.checks import InputError
    from vompc_edu.controllers import CONTROLLERS, make_controller
    from vompc_edu.formation import Formation, make_leader
    from vompc_edu.geometry import TruncatedVO, oca_halfplane, oca_rows
    from vompc_edu.halfplane import HalfPlane
    from vompc_edu.metrics import Metrics, closed_loop_cost, compute_metrics
    from vompc_edu.models import ASRModel, DoubleIntegrator, RobotModel, make_model
    from vompc_edu.mpc import VOMPCController
    from vompc_edu.plans import Obstacles, StepResult, TeamPlan
    from vompc_edu.report import make_report
    from vompc_edu.scenario import Scenario, list_scenarios, load_scenario, scenario_from_toml
    from vompc_edu.settings import CostWeights, MPCSettings
    from vompc_edu.sim import SimLog, Simulation, run_scenario
    from vompc_edu.sweep import load_spec, read_results, run_sweep


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'vompc_edu' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
