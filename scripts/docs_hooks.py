"""Generated content of the documentation site: figures and executed notebooks.

This file is a MkDocs hook (`hooks:` in `mkdocs.yml`) and a module the tests import. Two
kinds of page content come from the library at build time and are never committed:

* `build/docs-generated/images/*.png`: the figures of the theory pages and of "Reproducing
  the paper", drawn by `scripts/make_docs_figures.py`;
* `build/docs-generated/notebooks/*.ipynb`: the lecture notebooks of `notebooks/`
  (committed without outputs) executed top to bottom.

Each generated item carries a stamp, the SHA-256 of everything it depends on: the library's
sources and packaged scenarios plus the notebook (or the figure script). `on_pre_build`
regenerates what is missing or stale, and `on_files` serves the generated files as if they
were in `docs/` (`images/...`, `notebooks/...`), before mkdocs-jupyter turns the notebooks
into pages (it renders them with `execute: false`).

`pytest` executes every notebook through `execute_notebook` and writes the executed copy
where the site expects it, so `make test` (pytest, then `mkdocs build`) runs each notebook
once; `mkdocs build` on its own executes whatever is missing or stale.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "vompc_edu"
NOTEBOOKS = ROOT / "notebooks"
GENERATED = ROOT / "build" / "docs-generated"
IMAGES = GENERATED / "images"
EXECUTED = GENERATED / "notebooks"
FIGURE_SCRIPT = ROOT / "scripts" / "make_docs_figures.py"
STAMP_KEY = "vompc_edu"
CELL_TIMEOUT = 600
"""Longest a single notebook cell may run [s] before the execution counts as failed."""


# --------------------------------------------------------------------------------------
# stamps


def _library_files() -> list[Path]:
    files = [p for p in LIBRARY.rglob("*") if p.suffix in (".py", ".toml") and p.is_file()]
    return sorted(p for p in files if "__pycache__" not in p.parts)


def _digest(extra: list[Path]) -> str:
    h = hashlib.sha256()
    named = [(str(p.relative_to(LIBRARY)), p) for p in _library_files()]
    named += [(Path(p).name, Path(p)) for p in extra]
    for name, path in named:
        h.update(name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def notebook_stamp(source: Path) -> str:
    """Stamp of a notebook's executed copy: the notebook and the library it runs."""
    return _digest([Path(source).resolve()])


def figures_stamp() -> str:
    """Stamp of the generated figures: the figure script and the library it draws."""
    return _digest([FIGURE_SCRIPT])


# --------------------------------------------------------------------------------------
# notebooks


def notebook_sources() -> list[Path]:
    """The lecture notebooks, in lecture order."""
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def executed_path(source: Path) -> Path:
    """Where the executed copy of a notebook goes (served as `notebooks/<name>.ipynb`)."""
    return EXECUTED / Path(source).name


def _read_stamp(path: Path) -> str | None:
    try:
        meta = json.loads(path.read_text(encoding="utf-8")).get("metadata", {})
    except (OSError, ValueError):
        return None
    return meta.get(STAMP_KEY, {}).get("stamp")


def is_fresh(source: Path) -> bool:
    """Whether the executed copy exists and was produced from this notebook and library."""
    return _read_stamp(executed_path(source)) == notebook_stamp(source)


def kernel_environment() -> dict[str, str]:
    """Environment of a notebook kernel: the repository importable, matplotlib headless."""
    env = dict(os.environ)
    path = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + path if path else "")
    env["MPLBACKEND"] = "Agg"
    return env


def execute_notebook(source: Path, dest: Path | None = None) -> float:
    """Run a notebook top to bottom and write the executed copy; returns the wall time [s].

    Cells run in the notebook's own directory. A cell that raises stops the run with
    `nbclient.exceptions.CellExecutionError` (its traceback in the message), and nothing is
    written.
    """
    import nbformat
    from nbclient import NotebookClient

    source = Path(source).resolve()
    dest = executed_path(source) if dest is None else Path(dest)
    stamp = notebook_stamp(source)
    nb = nbformat.read(source, as_version=4)
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(source.parent)}},
    )
    start = time.perf_counter()
    # The kernel's own stdout and stderr (solver banners, transport warnings) stay quiet;
    # cell outputs and errors come through the messaging protocol.
    client.execute(env=kernel_environment(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    _drop_widget_views(nb)
    nb.metadata[STAMP_KEY] = {"stamp": stamp, "seconds": round(seconds, 2)}
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    nbformat.write(nb, tmp)
    os.replace(tmp, dest)
    return seconds


WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


def _drop_widget_views(nb) -> None:
    """Keep an executed notebook's widgets (the sliders of notebooks 1 and 5) as text only.

    Sliders need a live kernel; with their views and state kept, the rendered page would
    load a widget manager from a CDN to draw sliders that move nothing. Each view keeps its
    `text/plain` form.
    """
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            output.get("data", {}).pop(WIDGET_VIEW, None)


def ensure_notebooks(workers: int | None = None) -> dict[str, float]:
    """Execute every notebook whose executed copy is missing or stale, in parallel.

    Returns the wall time [s] of each notebook executed now (none when all are fresh).
    """
    stale = [p for p in notebook_sources() if not is_fresh(p)]
    if not stale:
        return {}
    workers = workers or min(len(stale), max(1, os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        times = list(pool.map(execute_notebook, stale))
    return {p.name: t for p, t in zip(stale, times, strict=True)}


# --------------------------------------------------------------------------------------
# figures


def ensure_figures(out: Path = IMAGES) -> bool:
    """Regenerate the figures when missing or stale; returns whether they were drawn now."""
    stamp_file = out / ".stamp"
    stamp = figures_stamp()
    if stamp_file.is_file() and stamp_file.read_text().strip() == stamp:
        return False
    done = subprocess.run(
        [sys.executable, str(FIGURE_SCRIPT), "--out", str(out)],
        env=kernel_environment(),
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if done.returncode:
        raise subprocess.CalledProcessError(done.returncode, done.args, done.stdout, done.stderr)
    stamp_file.write_text(stamp + "\n")
    return True


def write_notebook_times(path: Path = GENERATED / "notebook_times.md") -> Path:
    """Write a Markdown table of each executed notebook's run time (from its stamp)."""
    lines = ["| notebook | run time [s] |", "| --- | --- |"]
    total = 0.0
    for source in notebook_sources():
        try:
            meta = json.loads(executed_path(source).read_text(encoding="utf-8"))["metadata"]
            seconds = float(meta[STAMP_KEY]["seconds"])
        except (OSError, ValueError, KeyError):
            lines.append(f"| {source.stem} | not executed |")
            continue
        total += seconds
        lines.append(f"| {source.stem} | {seconds:.1f} |")
    lines.append(f"| all, one after the other | {total:.1f} |")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def generated_files() -> dict[str, Path]:
    """`{site path: file}` of everything generated: figures and executed notebooks."""
    out = {f"images/{p.name}": p for p in sorted(IMAGES.glob("*.png"))}
    for source in notebook_sources():
        out[f"notebooks/{source.name}"] = executed_path(source)
    return out


# --------------------------------------------------------------------------------------
# MkDocs hook events


def on_config(config, **kwargs):
    """Point `pymdownx.snippets` at the generated Markdown (tables of the figure script)."""
    snippets = config["mdx_configs"].setdefault("pymdownx.snippets", {})
    snippets["base_path"] = [str(GENERATED)]
    snippets["check_paths"] = True
    return config


def on_pre_build(config, **kwargs) -> None:
    """Draw stale figures and execute stale notebooks before MkDocs collects the files."""
    from mkdocs.exceptions import PluginError

    try:
        ensure_figures()
    except subprocess.CalledProcessError as exc:
        message = f"scripts/make_docs_figures.py failed with exit code {exc.returncode}"
        raise PluginError(f"{message}:\n{exc.stderr}") from exc
    try:
        ensure_notebooks()
    except Exception as exc:  # nbclient reports a failing cell with its traceback
        raise PluginError(f"executing the notebooks failed:\n{exc}") from exc
    write_notebook_times()


def _event_priority(priority: float):
    try:
        from mkdocs.plugins import event_priority
    except ImportError:  # imported by the tests without MkDocs installed
        return lambda f: f
    return event_priority(priority)


@_event_priority(100)  # before mkdocs-jupyter's on_files turns notebooks into pages
def on_files(files, config, **kwargs):
    """Serve the generated figures and notebooks as if they lived in `docs/`."""
    from mkdocs.structure.files import File

    for uri, path in generated_files().items():
        if path.is_file() and files.get_file_from_path(uri) is None:
            # a plain File rooted in GENERATED (not File.generated): mkdocs-jupyter's wrapper
            # derives the source path from src_dir
            site, urls = config["site_dir"], config["use_directory_urls"]
            files.append(File(uri, str(GENERATED), site, urls))
    return files
