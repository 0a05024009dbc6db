"""The lecture notebooks: committed clean, built from the library, each runs top to bottom.

Running a notebook writes its executed copy where the documentation site takes it from
(`build/docs-generated/notebooks/`, see `scripts/docs_hooks.py`), so that `make test` executes
every notebook once and `mkdocs build` afterwards only renders it.
"""

import ast
import importlib
import importlib.util
import json
import os
import pkgutil
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]


def _load_hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "scripts" / "docs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _load_hooks()
NOTEBOOKS = hooks.notebook_sources()
IDS = [p.stem for p in NOTEBOOKS]


def _cells(path, kind=None):
    nb = json.loads(path.read_text(encoding="utf-8"))
    return [c for c in nb["cells"] if kind is None or c["cell_type"] == kind]


def _source(cell):
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def _library_names():
    """Public functions and classes defined in vompc_edu's modules."""
    import vompc_edu

    names = set()
    for info in pkgutil.iter_modules(vompc_edu.__path__):
        if info.name.startswith("_") or info.name == "viewer":
            continue
        module = importlib.import_module(f"vompc_edu.{info.name}")
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if callable(obj):
                names.add(name)
    return names


def test_the_lectures_and_the_capstone_are_there_in_order():
    assert [p.name[:3] for p in NOTEBOOKS] == ["01_", "02_", "03_", "04_", "05_", "06_", "07_"]
    assert NOTEBOOKS[-1].name == "07_capstone_study.ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_committed_notebook_has_no_outputs(path):
    for cell in _cells(path, "code"):
        assert cell["outputs"] == [], f"a code cell of {path.name} holds outputs"
        assert cell["execution_count"] is None, f"a code cell of {path.name} was executed"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_opens_with_goals_and_math_and_ends_with_exercises(path):
    markdown = [_source(c) for c in _cells(path, "markdown")]
    opening = markdown[0]
    assert opening.startswith("# "), "the first cell is the lecture's title"
    assert "Learning goals" in opening
    assert "$$" in opening, "the opening cell states the math"
    headings = [line for text in markdown for line in text.splitlines() if line.startswith("## ")]
    assert headings[-1] == "## Exercises"


SOLUTIONS = ROOT / "notebooks" / "solutions" / "implement_it_yourself.py"


def _solution_signatures():
    tree = ast.parse(SOLUTIONS.read_text())
    return {
        node.name: [a.arg for a in node.args.args]
        for node in tree.body
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_")
    }


@pytest.mark.parametrize("path", NOTEBOOKS[:5], ids=IDS[:5])
def test_notebook_has_an_open_exercise_with_a_checker_and_a_solution_kept_apart(path):
    """An exercise cell defines a student function (its own name, body left open), passes it to
    a checker of vompc_edu.exercises; the solution with the same signature lives in
    notebooks/solutions/, never in the notebook."""
    cells = [c for c in _cells(path, "code") if "exercise" in c["metadata"].get("tags", [])]
    assert cells, f"{path.name} has no implement-it-yourself exercise"
    solutions = _solution_signatures()
    for cell in cells:
        tree = ast.parse(_source(cell))
        functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
        assert len(functions) == 1
        func = functions[0]
        assert func.name.startswith("my_")
        assert any(isinstance(n, ast.Raise) for n in ast.walk(func)), "the body is left open"
        assert solutions.get(func.name) == [a.arg for a in func.args.args]
        calls = [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, "id", "").startswith("check_")
        ]
        assert calls, "the cell runs its checker"
        assert calls[0].args[0].id == func.name
        import vompc_edu.exercises

        assert hasattr(vompc_edu.exercises, calls[0].func.id)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_uses_the_library_and_redefines_none_of_it(path):
    """Helpers and the exercises' student functions (`my_...`) have their own names."""
    code = "\n".join(
        "\n".join(line for line in _source(c).splitlines() if not line.lstrip().startswith("%"))
        for c in _cells(path, "code")
    )
    tree = ast.parse(code)
    imported = {
        node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module
    }
    assert any(m.startswith("vompc_edu") for m in imported)
    defined = {
        node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef | ast.ClassDef)
    }
    assert not defined & _library_names(), f"{path.name} redefines {defined & _library_names()}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_solution_cells_are_collapsed_and_tagged(path):
    for cell in _cells(path, "code"):
        if "solution" in cell["metadata"].get("tags", []):
            assert cell["metadata"].get("jupyter", {}).get("source_hidden") is True


SLIDERS = {"p_bx", "p_by", "v_bx", "v_by", "t_h", "responsibility"}


@pytest.mark.parametrize("path", [NOTEBOOKS[0], NOTEBOOKS[4]], ids=[IDS[0], IDS[4]])
def test_sliders_move_the_obstacle_the_vo_horizon_and_the_responsibility(path):
    """Sliders (ipywidgets) for p_B, v_B, t_h and the responsibility, made by the notebook's
    `slider`, redraw the figure; the drawing function is also called once directly, so that
    the executed notebook shows a figure."""
    code = "\n".join(
        "\n".join(line for line in _source(c).splitlines() if not line.lstrip().startswith("%"))
        for c in _cells(path, "code")
    )
    tree = ast.parse(code)
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    sliders = [
        c
        for c in calls
        if {k.arg for k in c.keywords} == SLIDERS
        and all(getattr(k.value.func, "id", None) == "slider" for k in c.keywords)
    ]
    assert len(sliders) == 1
    assert any(getattr(c.func, "attr", None) == "observe" for c in calls), "a move redraws"
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    direct = {
        c.func.id
        for c in calls
        if isinstance(c.func, ast.Name) and c.func.id in defined and not c.args and not c.keywords
    }
    assert any(name.startswith("draw_") for name in direct), "the figure is drawn once directly"


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs_top_to_bottom(path):
    hooks.execute_notebook(path)
    executed = hooks.executed_path(path)
    assert hooks.is_fresh(path), "the executed copy carries the notebook's and library's stamp"
    outputs = [o for c in _cells(executed, "code") for o in c["outputs"]]
    assert not [o for o in outputs if o["output_type"] == "error"]
    figures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert figures, f"{path.name} draws no figure"
    # sliders are kept as text: their state would make the page load a widget manager
    assert "widgets" not in json.loads(executed.read_text(encoding="utf-8"))["metadata"]
    assert not [o for o in outputs if hooks.WIDGET_VIEW in o.get("data", {})]
