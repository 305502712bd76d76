format: jb-book
root: intro
chapters:
  - file: notebooks/01_scenes
  - file: deviations
  - file: glossary
