# Jupyter Book 1.x (pip install "jupyter-book<2"); builds offline:
#   jupyter-book build book/
title: "mgtr_ref: MGTR, rebuilt section by section"
author: the mgtr_ref developers
execute:
  execute_notebooks: "off"   # show exactly the outputs that nbval validated
exclude_patterns: ["notebooks/*.py", "notebooks/*.cfg", "_build"]
sphinx:
  config:
    html_show_copyright: false
