"""The teachers' slides (``book/teacher/make_slides.py``): made from a notebook with its outputs,
one slide per heading, and every script, style and the MathJax they load read from files of
the repository, so that they show offline."""
import importlib.util
import re
from html.parser import HTMLParser
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("make_slides",
                                              ROOT / "book" / "teacher" / "make_slides.py")
make_slides = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_slides)


class _Loads(HTMLParser):
    """Every file a page loads: script sources and stylesheet links."""

    def __init__(self):
        super().__init__()
        self.loads, self.sections = [], 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "script" and a.get("src"):
            self.loads.append(a["src"])
        if tag == "link" and a.get("href"):
            self.loads.append(a["href"])
        if tag == "section":
            self.sections += 1


@pytest.mark.parametrize("name", ["00_overview", "09_gmm_losses_nms"])
def test_slides_load_nothing_from_the_network(tmp_path, name):
    out = tmp_path / "deck"
    html = make_slides.make_slides(make_slides.notebook_path(name), out)
    text = html.read_text(encoding="utf-8")
    page = _Loads()
    page.feed(text)
    required = re.findall(r'"([^"]+\.js)"', text.split("require(", 1)[1].split("function", 1)[0])
    assert len(page.loads) >= 5 and len(required) == 2, (page.loads, required)  # reveal, notes
    for url in page.loads + required:
        assert not re.match(r"[a-z]+:", url), f"{name}: loads {url} from the network"
        assert (html.parent / url).is_file(), f"{name}: {url} is not a file"
    assert "mermaid" not in text.lower()
    nb = nbformat.read(make_slides.notebook_path(name), as_version=4)
    headings = [c for c in nb.cells if c.cell_type == "markdown"
                and c.source.lstrip().startswith("#")]
    pictures = [c for c in nb.cells if make_slides._draws(c)]
    assert page.sections >= len(headings) + len(pictures) > 3
    assert text.count("data:image/png;base64") >= len(pictures)   # the committed outputs


def test_a_notebook_that_does_not_exist_is_one_line(capsys):
    assert make_slides.main(["99_nothing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "99_nothing" in err[0]
