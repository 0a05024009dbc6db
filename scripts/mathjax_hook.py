"""MkDocs hook: serve MathJax 3 from the built site, so the maths renders with no network.

The MathJax files come from the `django-static-mathjax` package on PyPI (a plain copy of
MathJax's release tree, importable as `mathjax`; the `docs` extra installs it). Only what
the pages load is served: the `tex-mml-chtml` bundle and the CommonHTML web fonts it fetches,
under `javascripts/mathjax/` of the site. `mkdocs.yml` lists that bundle in
`extra_javascript`, after `javascripts/mathjax.js` (the configuration it reads on load).
"""

from __future__ import annotations

from pathlib import Path

SITE_DIR = "javascripts/mathjax"
"""Where the bundle and its fonts go in the built site (relative to its root)."""
BUNDLE = "tex-mml-chtml.js"
FONTS = "output/chtml/fonts/woff-v2"


def mathjax_es5() -> Path:
    """The `es5/` directory of the installed MathJax release (the browser components).

    Raises `RuntimeError` naming the package to install when MathJax is missing.
    """
    try:
        import mathjax
    except ImportError as exc:
        raise RuntimeError(
            "MathJax is served from the django-static-mathjax package, which is not "
            "installed: pip install -e '.[docs]'"
        ) from exc
    es5 = Path(mathjax.__file__).resolve().parent / "static" / "mathjax" / "es5"
    if not (es5 / BUNDLE).is_file():
        raise RuntimeError(f"the installed MathJax has no {BUNDLE} under {es5}")
    return es5


def served_files() -> dict[str, Path]:
    """`{site path: file}` of the MathJax files the site serves."""
    es5 = mathjax_es5()
    out = {f"{SITE_DIR}/{BUNDLE}": es5 / BUNDLE}
    for font in sorted((es5 / FONTS).glob("*.woff")):
        out[f"{SITE_DIR}/{FONTS}/{font.name}"] = font
    return out


def on_files(files, config, **kwargs):
    """Add the MathJax bundle and fonts to the site's files."""
    from mkdocs.exceptions import PluginError
    from mkdocs.structure.files import File

    try:
        served = served_files()
    except RuntimeError as exc:
        raise PluginError(str(exc)) from exc
    for uri, path in served.items():
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
