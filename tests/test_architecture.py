"""The package's layout keeps to its rules: rooms of one idea, no reaches into private names.

* No module of `vompc_edu/` is longer than `MAX_MODULE_LINES`.
* No module imports another module's private (underscore) names, nor reads a private
  attribute of another `vompc_edu` module (``mpc._as_array``). A private module of a
  package (``viewer/_viser_compat.py``) is the package's own: its siblings may use it.
* No compiled (numba) function is imported from another module into one that compiles
  its own: numba's cache only notices edits to the file a compiled function is defined
  in, so a kernel calling another file's kernel could run stale code.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vompc_edu"
MODULES = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)
MAX_MODULE_LINES = 900


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def resolve(path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module_name(path).split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_is_one_room(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{lines} lines"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_private_reaches(path):
    tree = ast.parse(path.read_text())
    own = module_name(path)
    reaches = []
    modules_imported: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = resolve(path, node)
            if not source.startswith("vompc_edu"):
                continue
            package = own if path.name == "__init__.py" else own.rpartition(".")[0]
            for alias in node.names:
                sibling_module = (
                    source == package
                    and (PACKAGE.parent / package.replace(".", "/") / f"{alias.name}.py").exists()
                )
                if private(alias.name) and source != own and not sibling_module:
                    reaches.append(f"from {source} import {alias.name}")
                modules_imported[alias.asname or alias.name] = f"{source}.{alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("vompc_edu"):
                    modules_imported[alias.asname or alias.name.split(".")[0]] = alias.name
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in modules_imported
            and private(node.attr)
        ):
            reaches.append(f"{node.value.id}.{node.attr}")
    assert not reaches, reaches


def jitted(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            for dec in node.decorator_list:
                target = dec.func if isinstance(dec, ast.Call) else dec
                if isinstance(target, ast.Name) and target.id in {"njit", "jit"}:
                    names.append(node.name)
    return names


def test_no_compiled_function_is_shared_across_files():
    compiled = {module_name(path): set(jitted(path)) for path in MODULES}
    assert any(compiled.values()), "no numba kernels found"
    shared = []
    for path in MODULES:
        if not compiled[module_name(path)]:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and resolve(path, node) in compiled:
                source = resolve(path, node)
                shared += [f"{source}.{a.name}" for a in node.names if a.name in compiled[source]]
    assert not shared, shared
