"""The repository stands on its own: its docstrings and book never send a reader to files
outside it, and every section of the metrics specification they cite exists in the book."""
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _texts():
    for folder, pattern in (("mgtr_ref", "*.py"), ("book", "*.md"), ("notebooks", "*.py")):
        for path in sorted((ROOT / folder).rglob(pattern)):
            if "_build" not in path.parts:
                yield path, path.read_text()


def test_nothing_points_outside_the_repository():
    """Only the licensed real data may be read from ../shared (tests and notebooks skip
    without it); specifications and tools there are not part of what users get."""
    offenders = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p, text in _texts()
                 for m in re.finditer(r"shared/(specs|tools|paper)\S*", text)]
    assert not offenders, offenders


def _relative_links(markdown: str) -> list[str]:
    """The targets of the Markdown links and images that are files, not web pages or anchors
    (an anchor after the file name dropped)."""
    targets = re.findall(r"\]\(([^)\s]+)\)", markdown)
    return [t.split("#")[0] for t in targets
            if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


def test_every_relative_link_of_every_notebook_and_book_page_resolves():
    """Opened in JupyterLab from the repository root, a notebook's links (``../book/X.md``)
    reach files of the repository; the book, which reads the notebooks one folder deeper,
    rewrites ``../book/`` to ``../`` (``book/_ext/notebook_links.py``), which must reach the
    same files from ``book/notebooks``. A book page's links resolve from its own folder."""
    import json

    broken = []
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        text = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
        for target in _relative_links(text):
            in_lab = (path.parent / target).resolve()
            # The book resolves a link by its document's name (notebooks/NAME), not through
            # the book/notebooks symlink: normalise the path as text.
            in_book = Path(os.path.normpath(ROOT / "book" / "notebooks" /
                                            target.replace("../book/", "../", 1)))
            if not in_lab.is_file() or ROOT not in in_lab.parents:
                broken.append(f"{path.name}: {target} (JupyterLab)")
            if not in_book.is_file() or ROOT / "book" not in in_book.parents:
                broken.append(f"{path.name}: {target} (book)")
    for path in sorted((ROOT / "book").rglob("*.md")):
        if "_build" in path.parts:
            continue
        for target in _relative_links(path.read_text()):
            if target and not (path.parent / target).resolve().is_file():
                broken.append(f"{path.relative_to(ROOT)}: {target}")
    assert not broken, broken


def test_every_cited_spec_section_is_in_the_book():
    book = (ROOT / "book" / "womd_metrics.md").read_text()
    headings = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", book, re.M))
    cited = set()
    for path in (ROOT / "mgtr_ref" / "metrics").glob("*.py"):
        cited |= set(re.findall(r"spec(?: section)? (\d+(?:\.\d+)?)", path.read_text()))
    assert cited, "the metrics docstrings cite the specification's sections"
    assert cited <= headings, sorted(cited - headings)


def test_modules_name_the_notebooks_that_teach_them():
    """'Taught in notebook NN (notebooks/NAME.ipynb)' names a notebook that exists, and every
    notebook teaches at least one module."""
    named = {}
    for path in (ROOT / "mgtr_ref").rglob("*.py"):
        for nb in re.findall(r"Taught in notebook \w+ \(``notebooks/([\w.]+\.ipynb)``\)",
                             path.read_text()):
            named.setdefault(nb, []).append(path.name)
    notebooks = {p.name for p in (ROOT / "notebooks").glob("[0-9]*.ipynb")}
    assert set(named) <= notebooks, sorted(set(named) - notebooks)
    assert notebooks <= set(named), sorted(notebooks - set(named))


def test_doc_part_finds_paragraphs_by_their_words():
    import pytest

    from mgtr_ref.inputs import map_polylines
    from mgtr_ref.utils import doc_part
    part = doc_part(map_polylines, "Per point", "The token position")
    assert part.startswith("Per point") and "The token position" not in part
    assert "====" in part                                   # the feature table comes with it
    with pytest.raises(ValueError, match="begins with 'No such'"):
        doc_part(map_polylines, "No such")


def _imports_of(path: Path, modules: set[str], package: str) -> set[str]:
    """The package's modules that ``path`` imports, at the top or inside a function: ``from
    pkg import sub`` names the submodule ``pkg.sub``, ``from pkg.mod import name`` names
    ``pkg.mod``."""
    import ast

    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(package):
            subs = {f"{node.module}.{a.name}" for a in node.names} & modules
            found |= subs or ({node.module} & modules)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names} & modules
    return found


def test_no_two_modules_import_each_other():
    """The import graph of ``mgtr_ref`` has no circle, lazy imports included, so every module
    can be read without first reading the ones that use it (issue 29: training and
    pretrained, the ablation runner and its results imported each other)."""
    files = {}
    for path in (ROOT / "mgtr_ref").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {m: _imports_of(p, set(files), "mgtr_ref") - {m} for m, p in files.items()}
    for m in graph:                                 # a package's __init__ re-exports only
        graph[m] -= {p for p in graph if m.startswith(p + ".")}
    state: dict[str, int] = {}                      # 1: on the path, 2: done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            assert state.get(n) != 1, "import circle: " + " -> ".join([*path, m, n])
            if n not in state:
                visit(n, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert {"mgtr_ref.training.loop", "mgtr_ref.ablation.runner"} <= set(graph)
