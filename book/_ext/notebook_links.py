"""The book's one Sphinx extension: notebook links into the book, written for JupyterLab.

A notebook links to a page of the book as ``../book/deviations.md``. That path is right from
``notebooks/`` in the repository, which is where JupyterLab opens the notebooks (started from
the repository root, as the README says). The book reads the same notebooks through its
``book/notebooks`` link, one folder deeper, where the page is ``../deviations.md``. So, as
each notebook is read for the book, ``](../book/`` becomes ``](../`` in its text; nothing
else changes, and the notebook files themselves are never rewritten.
``tests/test_docs.py`` checks that every relative link of every notebook resolves.
"""


def _book_links(app, docname: str, source: list) -> None:
    if docname.startswith("notebooks/"):
        source[0] = source[0].replace("](../book/", "](../")


def setup(app):
    app.connect("source-read", _book_links)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
