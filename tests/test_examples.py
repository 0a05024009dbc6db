"""The numbered scripts in `examples/` run, and say what their docstrings promise.

Each is run in this process as ``__main__`` (as `python examples/NN_name.py` would), with
short durations where the script takes one; the checks read its printed lines.
"""

from __future__ import annotations

import re
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, *args: str, monkeypatch, capsys) -> str:
    path = EXAMPLES / name
    monkeypatch.setattr(sys, "argv", [str(path), *args])
    runpy.run_path(str(path), run_name="__main__")
    return capsys.readouterr().out


def test_every_example_is_numbered_documented_and_has_main():
    scripts = sorted(EXAMPLES.glob("*.py"))
    assert len(scripts) >= 4
    for k, path in enumerate(scripts, start=1):
        assert path.name.startswith(f"{k:02d}_"), path.name
        text = path.read_text()
        assert text.startswith('"""'), path.name
        assert "\ndef main(" in text, path.name
        assert 'if __name__ == "__main__":\n    main()' in text, path.name


def test_velocity_obstacle_allowed_side_is_collision_free(monkeypatch, capsys):
    out = run_example("01_velocity_obstacle.py", monkeypatch=monkeypatch, capsys=capsys)
    assert "inside the VO: True" in out
    allowed, inside = map(int, re.search(r"(\d+) sampled velocities allowed, (\d+)", out).groups())
    assert allowed > 100
    assert inside == 0


def test_one_step_solves_for_every_robot(monkeypatch, capsys):
    out = run_example("02_one_mpc_step.py", monkeypatch=monkeypatch, capsys=capsys)
    lines = [line for line in out.splitlines() if line.startswith("asr")]
    assert len(lines) == 3
    assert all(" solved, first input" in line for line in lines)


def test_closed_loop_prints_metrics_and_saves_the_figure(tmp_path, monkeypatch, capsys):
    figure = tmp_path / "paths.png"
    out = run_example(
        "03_closed_loop.py",
        "--duration",
        "5",
        "--figure",
        str(figure),
        monkeypatch=monkeypatch,
        capsys=capsys,
    )
    assert "collisions: 0" in out
    assert figure.stat().st_size > 1000


@pytest.mark.slow
def test_compare_controllers_shows_the_trade_off(monkeypatch, capsys):
    out = run_example("04_compare_controllers.py", monkeypatch=monkeypatch, capsys=capsys)
    rows = {
        line.split()[0]: [float(x) for x in line.split()[1:]]
        for line in out.splitlines()[1:]
        if line.strip()
    }
    assert set(rows) == {"vompc", "mpc", "orca"}
    assert rows["vompc"][0] == 0
    assert rows["orca"][0] == 0
    assert rows["mpc"][0] >= 1  # without the OCA rows the formation runs into the obstacle
    assert rows["vompc"][2] < rows["orca"][2]  # and VO-MPC keeps the formation better


def test_every_solver_reaches_the_same_positions(monkeypatch, capsys):
    out = run_example(
        "05_swap_solvers.py", "--duration", "2", monkeypatch=monkeypatch, capsys=capsys
    )
    gaps = [float(g) for g in re.findall(r"final positions (\S+) m off", out)]
    assert len(gaps) >= 3
    assert max(gaps) < 1e-2  # [m] ADMM solvers at their tolerance; the others far closer


def test_scenario_from_text_runs_and_reports_the_broken_field(monkeypatch, capsys):
    out = run_example("06_scenario_from_text.py", monkeypatch=monkeypatch, capsys=capsys)
    assert "two_robots: 0 collisions" in out
    assert "error: broken.toml: obstacles[0].radius: must be positive" in out


def test_top_level_api_names_what_it_exports():
    import vompc_edu

    assert set(vompc_edu.__all__) - {"__version__"} == set(vompc_edu._PUBLIC)
    for name, module in vompc_edu._PUBLIC.items():
        assert getattr(vompc_edu, name) is getattr(__import__(module, fromlist=[name]), name)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = vompc_edu.nope
