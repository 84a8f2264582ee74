format: jb-book
root: nbs/index
chapters:
  - file: nbs/00_core
