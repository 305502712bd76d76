"""Check the built book in a real browser, offline: the maths renders, images and links resolve.

    jupyter-book build book/ -W -n            # first: the HTML, warnings as errors
    python book/check_rendering.py [PAGE.html ...] [--browser chromium]

Every page of ``book/_build/html`` (or the pages named) is checked:

* **maths** (pages that have any): opened in headless Chromium, with the network switched off,
  and the DOM read back after MathJax ran: there must be MathJax output (``mjx-container``
  elements), none of them a MathJax error, and no raw TeX left in the text (``$$``, ``\\(``,
  ``\\[``). The MathJax used is the copy in ``book/_static/mathjax``;
* **images**: every ``<img>`` names a file of the build that decodes as an image;
* **links**: every relative link names a file of the build and, with a ``#fragment``, an
  element with that id there.

Prints one line per problem and exits 1 if there is any, 2 if no browser was found. Debian's
``chromium`` package provides the browser (``apt-get install chromium``).
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

BUILD = Path(__file__).resolve().parent / "_build" / "html"
BROWSERS = ("chromium", "chromium-browser", "google-chrome")


class _Page(HTMLParser):
    """The ids, links, images and visible text of one HTML page."""

    def __init__(self):
        super().__init__()
        self.ids, self.links, self.images, self.text = set(), [], [], []
        self.math, self.errors, self._skip = 0, 0, 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        if tag == "img" and a.get("src"):
            self.images.append(a["src"])
        if tag == "mjx-container":
            self.math += 1
        if tag == "mjx-merror":
            self.errors += 1
        if tag in ("script", "style", "pre", "code", "textarea"):
            self._skip += 1

    def handle_endtag(self, tag):
        if tag in ("script", "style", "pre", "code", "textarea") and self._skip:
            self._skip -= 1

    def handle_data(self, data):
        if not self._skip:
            self.text.append(data)


def parse(html: str) -> _Page:
    page = _Page()
    page.feed(html)
    return page


def rendered_dom(browser: str, page: Path) -> str:
    """The page's DOM after its scripts ran, from headless Chromium without network."""
    out = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
         "--virtual-time-budget=20000", "--dump-dom", page.resolve().as_uri()],
        capture_output=True, text=True, timeout=120)
    if out.returncode:
        raise RuntimeError(f"{browser} failed on {page}: {out.stderr.strip()[-300:]}")
    return out.stdout


def _is_image(path: Path) -> bool:
    import matplotlib.image

    if path.suffix.lower() == ".svg":
        return path.read_text(errors="replace").lstrip().startswith(("<svg", "<?xml"))
    try:
        matplotlib.image.imread(path)
        return True
    except (OSError, ValueError, SyntaxError):
        return False


def check_page(page: Path, browser: str, cache: dict) -> list[str]:
    """Problems found on one page (module docstring)."""
    problems = []
    source = page.read_text()
    static = parse(source)
    name = page.relative_to(BUILD)
    for src in static.images:
        target = (page.parent / unquote(urlparse(src).path)).resolve()
        if urlparse(src).scheme in ("http", "https"):
            problems.append(f"{name}: image {src} needs the network")
        elif urlparse(src).scheme == "data":
            continue
        elif not target.is_file() or not _is_image(target):
            problems.append(f"{name}: image {src} does not load")
    for href in static.links:
        url = urlparse(href)
        if url.scheme or href.startswith(("mailto:", "//")):
            continue
        target = (page.parent / unquote(url.path)).resolve() if url.path else page.resolve()
        if not target.is_file():
            problems.append(f"{name}: link {href} names no file of the book")
            continue
        if url.fragment and target.suffix == ".html":
            if target not in cache:
                cache[target] = parse(target.read_text()).ids
            if url.fragment not in cache[target]:
                problems.append(f"{name}: link {href} names no element #{url.fragment}")
    has_maths = "class=\"math" in source or "\\(" in source or "$$" in source
    if has_maths:
        dom = parse(rendered_dom(browser, page))
        text = " ".join(dom.text)
        if not dom.math:
            problems.append(f"{name}: no maths was rendered (no mjx-container)")
        if dom.errors:
            problems.append(f"{name}: {dom.errors} MathJax error(s)")
        for raw in ("$$", "\\(", "\\["):
            if raw in text:
                where = text.index(raw)
                problems.append(f"{name}: raw TeX {raw!r} left in the text: "
                                f"{text[max(0, where - 40): where + 40]!r}")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pages", nargs="*", help="HTML pages of the build (default: all)")
    ap.add_argument("--browser", help="browser executable (default: the first found of "
                    + ", ".join(BROWSERS) + ")")
    args = ap.parse_args(argv)
    browser = args.browser or next((b for b in BROWSERS if shutil.which(b)), None)
    if browser is None:
        print("no browser found (apt-get install chromium)", file=sys.stderr)
        return 2
    pages = [Path(p) for p in args.pages] or sorted(
        p for p in BUILD.rglob("*.html") if "_static" not in p.parts and
        "_sources" not in p.parts and p.name not in ("genindex.html", "search.html"))
    cache: dict = {}
    problems, maths = [], 0
    for page in pages:
        found = check_page(page.resolve(), browser, cache)
        problems += found
        maths += bool(re.search(r"class=\"math", page.read_text()))
    for line in problems:
        print(line)
    print(f"{len(pages)} page(s) checked ({maths} with maths) in {browser}: "
          f"{len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
