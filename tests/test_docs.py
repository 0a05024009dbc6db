"""The documentation site: every page in the nav, every named object real, every figure drawn.

`mkdocs build --strict` (the last step of `make test`) checks links and the nav against the
files; these tests check what it cannot: that the paper-to-code map and the other pages name
objects that exist, that the map covers every numbered equation and Algorithm 1's lines, and
that the figure script draws every image the pages show.
"""

import ast
import dataclasses
import importlib
import importlib.util
import inspect
import json
import os
import pkgutil
import re
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
# pages written alongside other parts of the project (they may hold other names)
OWN_PAGES = sorted(
    p
    for p in DOCS.rglob("*.md")
    if p.relative_to(DOCS).as_posix()
    not in {"viewer.md", "sweeps.md", "vo-vs-mpc.md", "benchmarks.md", "scenario-format.md"}
)


def _load_hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "scripts" / "docs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _load_hooks()


def resolve(dotted: str) -> None:
    """Import `dotted` (module, then attributes); raise AssertionError naming what is missing.

    An attribute may also be a dataclass field without a default or an attribute set on
    `self` in the class's source: both exist on every instance but not on the class.
    """
    parts = dotted.split(".")
    obj, i = None, len(parts)
    while i > 0:
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ModuleNotFoundError:
            i -= 1
    assert obj is not None, f"{dotted}: no module"
    for k, attr in enumerate(parts[i:], start=i):
        if hasattr(obj, attr):
            obj = getattr(obj, attr)
            continue
        last = k == len(parts) - 1
        if inspect.isclass(obj) and last:
            if dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
                return
            if re.search(rf"self\.{attr}\b\s*(:[^=]*)?=", inspect.getsource(obj)):
                return
        raise AssertionError(f"{dotted}: {'.'.join(parts[:k])} has no attribute {attr!r}")


def _names(text: str) -> set[str]:
    return set(re.findall(r"`(vompc_edu(?:\.\w+)+)`", text))


def test_resolve_rejects_a_missing_name():
    resolve("vompc_edu.geometry.oca_halfplane")
    resolve("vompc_edu.qp.StageData.reference")
    with pytest.raises(AssertionError):
        resolve("vompc_edu.geometry.no_such_function")
    with pytest.raises(AssertionError):
        resolve("vompc_edu.mpc.StepResult.no_such_field")


def test_paper_to_code_map_names_real_objects():
    names = _names((DOCS / "paper-to-code.md").read_text())
    assert len(names) > 50
    for name in sorted(names):
        resolve(name)


@pytest.mark.parametrize("page", OWN_PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_page_names_real_objects(page):
    for name in sorted(_names(page.read_text())):
        resolve(name)


def test_robustness_page_names_real_tests():
    """Every `file::test` the robustness page cites is a test function of that file."""
    cited = set(re.findall(r"`(test_\w+\.py)::(test_\w+)`", (DOCS / "robustness.md").read_text()))
    assert len(cited) > 40
    for file, name in sorted(cited):
        source = (ROOT / "tests" / file).read_text()
        assert re.search(rf"^def {name}\(", source, flags=re.M), f"{file}::{name}"


def test_paper_to_code_map_covers_every_equation_and_algorithm_line():
    text = (DOCS / "paper-to-code.md").read_text()
    equations, algorithm = text.split("## Algorithm 1")
    rows = set(re.findall(r"^\| \((\d+)\) \|", equations, flags=re.M))
    assert rows == {str(n) for n in range(1, 15)}
    lines = re.findall(r"^\| (\d) \|", algorithm.split("## Figures")[0], flags=re.M)
    assert lines == [str(n) for n in range(1, 8)]
    assert "## Where the toolkit departs from the paper" in text


def _nav_entries(node):
    if isinstance(node, str):
        yield node
    elif isinstance(node, list):
        for item in node:
            yield from _nav_entries(item)
    elif isinstance(node, dict):
        for value in node.values():
            yield from _nav_entries(value)


def test_every_page_is_in_the_nav_and_every_nav_entry_exists():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    nav = set(_nav_entries(config["nav"]))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert pages <= nav, f"pages missing from the nav: {sorted(pages - nav)}"
    generated = {f"notebooks/{p.name}" for p in hooks.notebook_sources()}
    missing = nav - pages - generated
    assert not missing, f"nav entries without a page: {sorted(missing)}"
    assert generated <= nav, "every lecture notebook is in the nav"


def test_every_module_has_an_api_page():
    import vompc_edu

    modules = [m.name for m in pkgutil.iter_modules(vompc_edu.__path__)]
    for name in modules:
        if name.startswith("_") or name == "viewer":  # the viewer has its own guide
            continue
        page = DOCS / "api" / f"{name}.md"
        assert page.is_file(), f"no API page for vompc_edu.{name}"
        assert f"::: vompc_edu.{name}" in page.read_text()


def test_stamp_changes_with_the_notebook_and_only_with_it(tmp_path):
    source = hooks.notebook_sources()[0]
    copy = tmp_path / source.name
    copy.write_bytes(source.read_bytes())
    assert hooks.notebook_stamp(copy) == hooks.notebook_stamp(source)
    nb = json.loads(copy.read_text())
    nb["cells"][0]["source"] = ["# changed\n"]
    copy.write_text(json.dumps(nb))
    assert hooks.notebook_stamp(copy) != hooks.notebook_stamp(source)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_figure_script_draws_every_image_and_table_the_pages_use():
    # Into the site's generated directory, as `mkdocs build` would: no figure is drawn twice.
    hooks.ensure_figures()
    text = "\n".join(p.read_text() for p in OWN_PAGES)
    images = set(re.findall(r"\((?:\.\./)*images/([\w-]+\.png)\)", text))
    assert images, "the pages show figures"
    drawn = {p.name for p in hooks.IMAGES.glob("*.png")}
    assert images <= drawn, f"not drawn by the script: {sorted(images - drawn)}"
    snippets = set(re.findall(r'^--8<-- "([\w/.-]+)"', text, flags=re.M))
    for snippet in snippets - {"notebook_times.md"}:  # the hook writes that one
        assert (hooks.GENERATED / snippet).is_file(), f"{snippet} is not generated"
    assert (hooks.IMAGES / ".stamp").read_text().strip() == hooks.figures_stamp()


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    "page",
    [p for p in OWN_PAGES if "```python" in p.read_text()],
    ids=lambda p: p.relative_to(DOCS).as_posix(),
)
def test_python_examples_in_the_page_run(page, tmp_path, monkeypatch):
    # The blocks of one page run in order in one namespace, as a reader would paste them.
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, f"{page.name}: example", "exec"), namespace)


VIEWER = ROOT / "vompc_edu" / "viewer"


def _label_values(node, loops: dict, module) -> list[str]:
    """The labels a `gui.add_*` call's first argument takes: a string, or an f-string whose
    names are the variables of enclosing `for NAME in MODULE_CONSTANT` loops."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if not isinstance(node, ast.JoinedStr):
        return []
    values = [""]
    for part in node.values:
        if isinstance(part, ast.Constant):
            values = [v + part.value for v in values]
        elif isinstance(part.value, ast.Name) and part.value.id in loops:
            options = getattr(module, loops[part.value.id])
            values = [v + str(o) for v in values for o in options]
        else:
            return []
    return values


def viewer_controls() -> set[str]:
    """Every control of the viewer's panel as "Folder › Label", read from the viewer's source.

    A control is a `*.add_<kind>(label, ...)` call inside a `with *.add_folder(name)` block of
    a module of `vompc_edu.viewer`; a folder alone is "Folder".
    """
    controls: set[str] = set()
    for path in sorted(VIEWER.glob("*.py")):
        module = importlib.import_module(f"vompc_edu.viewer.{path.stem}")

        def visit(node, folder, loops, module=module):
            if isinstance(node, ast.With):
                for item in node.items:
                    call = item.context_expr
                    if (
                        isinstance(call, ast.Call)
                        and isinstance(call.func, ast.Attribute)
                        and call.func.attr == "add_folder"
                        and call.args
                    ):
                        (name,) = _label_values(call.args[0], loops, module)
                        controls.add(name)
                        for child in node.body:
                            visit(child, name, loops)
                        return
            if (
                isinstance(node, ast.For)
                and isinstance(node.target, ast.Name)
                and isinstance(node.iter, ast.Name)
                and hasattr(module, node.iter.id)
            ):
                loops = {**loops, node.target.id: node.iter.id}
            if (
                folder
                and isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr.startswith("add_")
                and node.func.attr != "add_folder"
                and node.args
            ):
                for label in _label_values(node.args[0], loops, module):
                    controls.add(f"{folder} › {label}")
            for child in ast.iter_child_nodes(node):
                visit(child, folder, loops)

        visit(ast.parse(path.read_text()), None, {})
    return controls


def test_viewer_controls_are_read_from_the_source():
    controls = viewer_controls()
    # a plain label, a label built in a loop over the cost weights, the other module's folder
    source = (VIEWER / "gui.py").read_text()
    assert '"VO horizon tau [s]"' in source
    assert "MPC › VO horizon tau [s]" in controls
    assert "MPC › Weight formation" in controls
    assert "Presenter › Become presenter" in controls
    assert "MPC › Weight nonsense" not in controls
    assert "Run › Fit view" not in controls, "a control is named with its own folder"


def test_viewer_lab_has_six_tasks_each_predicted_before_it_is_run():
    text = (DOCS / "viewer-lab.md").read_text()
    tasks = re.split(r"^## Task \d+: ", text, flags=re.M)[1:]
    assert len(tasks) == 6
    for k, task in enumerate(tasks, start=1):
        predict, run = task.find("**Predict.**"), task.find("**Run.**")
        answer = task.find('??? note "What you should see"')
        assert 0 <= predict < run < answer, f"task {k}: Predict, then Run, then the answer"
    assert "--mode present" in text
    assert "--mode sandbox" in text


def test_viewer_lab_names_real_controls():
    named = set(re.findall(r"`([^`]+ › [^`]+)`", (DOCS / "viewer-lab.md").read_text()))
    assert len(named) > 15
    missing = named - viewer_controls()
    assert not missing, f"not controls of the viewer: {sorted(missing)}"
