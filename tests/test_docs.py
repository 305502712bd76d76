"""The repository stands on its own: its docstrings and book never send a reader to files
outside it, and every section of the metrics specification they cite exists in the book."""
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
