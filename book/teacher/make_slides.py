"""Slides for each class, made from the notebooks: reveal.js through nbconvert, shown offline.

    python book/teacher/make_slides.py                      # every notebook
    python book/teacher/make_slides.py 09_gmm_losses_nms    # one (name, .ipynb or path)
    python book/teacher/make_slides.py --out DIR            # elsewhere (default: beside this)

Writes ``NAME.slides.html`` per notebook, with its committed outputs (nothing is executed).
Open one in a browser; ``s`` opens the speaker view, ``Esc`` the overview. Each Markdown cell
that starts with a heading starts a slide; a code cell that draws a picture starts a slide
below it (reveal.js's vertical "subslide"), so each picture fills the screen; every other
cell continues the slide above, which scrolls when it is long. A notebook's own slide-show
metadata (JupyterLab's property inspector), where it has any, is left as it is.

Offline: reveal.js 4.0.2, RequireJS 2.3.6 and jQuery 2.2.4 lie in ``slides/assets`` (MIT
licences beside them), MathJax 3 is the book's copy (``book/_static/mathjax``), and the
template (``slides/template/mgtr_reveal``) drops nbconvert's Mermaid import, the one other
file it would fetch. The pages link to these files by relative paths, so keep the output
where its paths lead (or copy ``assets`` and ``_static/mathjax`` along with it).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
NOTEBOOKS = ROOT / "notebooks"
ASSETS = HERE / "slides" / "assets"
TEMPLATES = HERE / "slides" / "template"
MATHJAX = ROOT / "book" / "_static" / "mathjax" / "tex-chtml.js"


def _draws(cell) -> bool:
    return cell.cell_type == "code" and any(
        "image/png" in out.get("data", {}) for out in cell.get("outputs", []))


def mark_slides(nb) -> None:
    """Give every cell without slide-show metadata its slide type (module docstring)."""
    for cell in nb.cells:
        show = cell.metadata.setdefault("slideshow", {})
        if "slide_type" in show:
            continue
        if cell.cell_type == "markdown" and cell.source.lstrip().startswith("#"):
            show["slide_type"] = "slide"
        elif _draws(cell):
            show["slide_type"] = "subslide"
        else:
            show["slide_type"] = "-"


def exporter(out: Path):
    """nbconvert's SlidesExporter with the course template and every URL local to ``out``."""
    from nbconvert import SlidesExporter
    from traitlets.config import Config

    rel = lambda p: Path(os.path.relpath(p, out)).as_posix()  # noqa: E731
    c = Config()
    c.SlidesExporter.reveal_url_prefix = rel(ASSETS / "reveal.js")
    c.SlidesExporter.reveal_theme = "serif"        # the one theme that imports no web font
    c.SlidesExporter.reveal_scroll = True
    c.SlidesExporter.jquery_url = rel(ASSETS / "jquery.min.js")
    c.SlidesExporter.require_js_url = rel(ASSETS / "require.js")
    c.SlidesExporter.mathjax_url = rel(MATHJAX)
    return SlidesExporter(config=c, template_name="mgtr_reveal",
                          extra_template_basedirs=[str(TEMPLATES)])


def notebook_path(name: str) -> Path:
    """A notebook by its name (``09_gmm_losses_nms``), its file name or its path."""
    path = Path(name)
    if path.suffix != ".ipynb":
        path = path.with_suffix(".ipynb")
    if not path.exists():
        path = NOTEBOOKS / path.name
    if not path.exists():
        raise FileNotFoundError(f"{name}: no such notebook (looked in {NOTEBOOKS})")
    return path


def make_slides(notebook: Path, out: Path) -> Path:
    """Write ``out/NAME.slides.html`` from one notebook; returns its path."""
    import nbformat

    nb = nbformat.read(notebook, as_version=4)
    mark_slides(nb)
    body, _ = exporter(out).from_notebook_node(nb, resources={"metadata": {
        "name": notebook.stem}})
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{notebook.stem}.slides.html"
    tmp = target.with_name(target.name + ".part")
    tmp.write_text(body, encoding="utf-8")
    tmp.replace(target)                       # a failed write leaves the old slides intact
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", help="names or paths (default: all)")
    parser.add_argument("--out", type=Path, default=HERE / "slides")
    args = parser.parse_args(argv)
    try:
        paths = ([notebook_path(n) for n in args.notebooks] if args.notebooks
                 else sorted(NOTEBOOKS.glob("[0-9]*.ipynb")))
    except FileNotFoundError as e:
        print(f"make_slides: {e}", file=sys.stderr)
        return 2
    for path in paths:
        print(make_slides(path, args.out.resolve()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
