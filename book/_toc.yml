format: jb-book
root: intro
chapters:
  - file: notebooks/01_scenes
  - file: notebooks/10_metrics
  - file: deviations
  - file: glossary
