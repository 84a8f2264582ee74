# Jupyter Book 1.x configuration. The book shows the outputs committed in the notebooks (they are executed by
# `nbdev-test --save` when a chapter changes), so building it runs no code and needs no network.
title: "dms: Dynamic Motion Synthesis"
author: dms developers
copyright: "2026"
only_build_toc_files: true
execute:
  execute_notebooks: "off"
exclude_patterns: [_build, _proc, _docs, dms, tests, tools, .venv, .cache, .pytest_cache, .hypothesis, demo, demo_out, runs, "**/.ipynb_checkpoints", README.md]
html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  extra_footer: ""
parse:
  myst_enable_extensions: [dollarmath, amsmath, colon_fence]
sphinx:
  # tools/dms_book.py: MathJax served from the book itself (offline), nbdev directives hidden in code cells
  local_extensions:
    dms_book: tools/
  config:
    html_static_path: [_static]
    html_show_copyright: false
    nb_merge_streams: true
    # Notebooks are nbdev notebooks: their `#|` directives are plain comments to Sphinx.
    # IPython's `!command` lines in non-executed cells are not Python; Pygments then falls back to plain text.
    suppress_warnings: ["mystnb.unknown_mime_type", "misc.highlighting_failure"]
