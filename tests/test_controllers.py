"""The controller registry: every kind the interfaces list builds, steps and runs as named."""

from __future__ import annotations

import numpy as np
import pytest

from vompc_edu import cli, controllers, sim
from vompc_edu.baselines import ORCAController, mpc_without_vo_settings
from vompc_edu.checks import InputError
from vompc_edu.controllers import CONTROLLER_KINDS, CONTROLLERS, make_controller, settings_for
from vompc_edu.mpc import VOMPCController
from vompc_edu.plans import Obstacles, StepResult
from vompc_edu.scenario import load_scenario
from vompc_edu.sim import Simulation


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper_obstacles")


def test_every_kind_has_a_description_and_the_interfaces_list_the_registry():
    assert set(CONTROLLER_KINDS) == {"vompc", "mpc", "orca", "orca_formation"}
    for name, kind in CONTROLLERS.items():
        assert kind.name == name
        assert kind.description
        assert "\n" not in kind.description
    assert sim.CONTROLLER_KINDS is CONTROLLER_KINDS
    run = cli.build_parser()._subparsers._group_actions[0].choices["run"]
    choices = next(a.choices for a in run._actions if a.dest == "controller")
    assert tuple(choices) == CONTROLLER_KINDS


def test_mpc_kind_runs_without_oca_rows_and_orca_formation_couples(scenario):
    base = scenario.mpc
    assert settings_for("mpc", base) == mpc_without_vo_settings(base)
    assert not settings_for("mpc", base).avoid_obstacles
    assert settings_for("vompc", base) is base
    model = scenario.build_model()
    common = {"n_obstacles": 1, "n_robots": len(scenario.robots)}
    built = {k: make_controller(k, model, base, scenario.leader, **common) for k in CONTROLLERS}
    assert isinstance(built["vompc"], VOMPCController)
    assert isinstance(built["mpc"], VOMPCController)
    assert built["mpc"].settings == mpc_without_vo_settings(base)
    assert isinstance(built["orca"], ORCAController)
    assert not built["orca"].formation
    assert built["orca_formation"].formation


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_the_simulation_steps_the_controller_the_registry_builds(scenario, kind):
    """One step through `Simulation` equals the step of a controller built by hand."""
    simulation = Simulation(scenario, kind)
    got = simulation.solve()
    model = scenario.build_model()
    team = simulation.team_plan()
    for i, robot in enumerate(scenario.robots):
        neighbours = scenario.formation.neighbours(i)
        offsets = np.array([scenario.robots[j].offset for j in neighbours]).reshape(-1, 2)
        settings = mpc_without_vo_settings(scenario.mpc) if kind == "mpc" else scenario.mpc
        common = dict(
            offset=robot.offset,
            index=i,
            neighbours=neighbours,
            neighbour_offsets=offsets,
            safety_radius=robot.safety_radius,
        )
        if kind.startswith("orca"):
            hand = ORCAController(
                model, settings, scenario.leader, formation=kind == "orca_formation", **common
            )
        else:
            hand = VOMPCController(
                model,
                settings,
                scenario.leader,
                n_obstacles=len(simulation.obstacles),
                n_robots=len(scenario.robots),
                **common,
            )
        want = hand.make_step(simulation.states[i], 0.0, simulation.obstacles, team)
        assert isinstance(got[i], StepResult)
        np.testing.assert_allclose(got[i].input, want.input, atol=1e-9)


def test_an_unknown_kind_names_the_field_and_a_likely_typo(scenario):
    with pytest.raises(InputError, match="controller: must be one of") as info:
        Simulation(scenario, "vompcc")
    assert "did you mean 'vompc'?" in str(info.value)
    with pytest.raises(InputError, match="controller"):
        controllers.make_controller("pid", None, None, None)


def test_set_obstacles_is_recorded_through_the_log(scenario):
    simulation = Simulation(scenario)
    moved = Obstacles(np.array([[1.0, 2.0]]), np.array([[0.1, 0.0]]), np.array([0.25]))
    before = simulation.log.arrays()  # fills the log's cache, which the edit must drop
    assert not np.array_equal(before["obstacle_positions"][-1], moved.positions)
    simulation.set_obstacles(moved)
    arrays = simulation.log.arrays()
    np.testing.assert_array_equal(arrays["obstacle_positions"][-1], moved.positions)
    np.testing.assert_array_equal(arrays["obstacle_radii"][-1], moved.radii)


@pytest.mark.parametrize("kind", ["vompc", "mpc"])
def test_a_step_checks_its_arguments_once_and_runs_its_model_unchecked(scenario, kind):
    """After the step's own check of `x0`, no model call inside it validates again."""
    simulation = Simulation(scenario, kind)
    simulation.make_step()  # a plan to shift, as in every later step
    controller = simulation.controllers[0]
    calls = []
    model = controller.model
    for name in ("validate_state", "validate_input"):
        original = getattr(model, name)

        def counted(*args, _original=original, _name=name, **kwargs):
            calls.append(_name)
            return _original(*args, **kwargs)

        setattr(model, name, counted)
    try:
        result = controller.make_step(
            simulation.states[0], simulation.t, simulation.obstacles, simulation.team_plan()
        )
    finally:
        for name in ("validate_state", "validate_input"):
            delattr(model, name)
    assert result.fallback == "none"
    assert calls == []
