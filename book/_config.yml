# Jupyter Book 1.x (pip install "jupyter-book<2"); builds offline:
#   jupyter-book build book/
title: "mgtr_ref: MGTR, rebuilt section by section"
author: the mgtr_ref developers
execute:
  execute_notebooks: "off"   # show exactly the outputs that nbval validated
exclude_patterns: ["notebooks/*.py", "notebooks/*.cfg", "_build", "teacher/*"]
sphinx:
  # Notebook links into the book are written for JupyterLab (../book/X.md); the book reads
  # the notebooks one folder deeper and rewrites them to ../X.md as it reads them.
  local_extensions:
    notebook_links: _ext/
  config:
    html_show_copyright: false
    # MathJax 3.2.2 ships in _static/mathjax (tex-chtml, its fonts and TeX extensions;
    # Apache-2.0, LICENSE beside it): the maths renders offline, with no CDN.
    mathjax_path: mathjax/tex-chtml.js
