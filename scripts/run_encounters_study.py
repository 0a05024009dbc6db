"""Run a packaged study, write its report, and put the report into docs/sweeps.md.

    python scripts/run_encounters_study.py [--study encounters] [--out results/sweeps/encounters]
                                           [--workers 2] [--scheduler tcp://host:8786]

The sweep resumes: a rerun only executes missing runs, so this also refreshes the docs from
results already computed. Figures are copied to docs/images/STUDY-*.png and the report's
tables replace the text between the `<!-- STUDY-report:start -->` and `:end -->` markers
in docs/sweeps.md (or the page given with --page).
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vompc_edu.report import make_report  # noqa: E402
from vompc_edu.sweep import load_spec, run_sweep  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="encounters")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--docs", type=Path, default=ROOT / "docs")
    parser.add_argument("--page", default="sweeps.md", help="docs page with the markers")
    args = parser.parse_args(argv)

    spec = load_spec(args.study)
    out = args.out or ROOT / "results" / "sweeps" / spec.name
    summary = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers)
    print(
        f"{spec.name}: {summary.ran} runs now, {summary.skipped} already done, "
        f"{summary.failed} failed, {summary.wall_time:.1f} s"
    )
    report = make_report(out, dpi=90)
    images = args.docs / "images"
    images.mkdir(parents=True, exist_ok=True)
    text = report.markdown.read_text("utf-8")
    for path in report.figures:
        target = images / f"{spec.name}-{path.name}"
        shutil.copyfile(path, target)
        text = text.replace(f"]({path.name})", f"](images/{target.name})")
    # the report's own title becomes a sub-section of the docs page
    body = re.sub(r"^# .*\n", "", text, count=1)
    body = re.sub(r"^## ", "#### ", body, flags=re.M)
    page = args.docs / args.page
    content = page.read_text("utf-8")
    if f"<!-- {spec.name}-report:start -->" not in content:
        print(f"{page}: no markers for {spec.name}; report left in {report.markdown}")
        return 1
    content = replace_section(content, f"{spec.name}-report", body.strip())
    if f"<!-- {spec.name}-spec:start -->" in content:
        content = replace_section(content, f"{spec.name}-spec", f"```toml\n{spec.text}```")
    page.write_text(content, encoding="utf-8")
    print(f"updated {page} and {len(report.figures)} figures in {images}")
    return 0


def replace_section(content: str, marker: str, body: str) -> str:
    """Replace the text between `<!-- marker:start -->` and `<!-- marker:end -->`."""
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    head, rest = content.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{body}\n{end}{tail}"


if __name__ == "__main__":
    sys.exit(main())
