# Jupyter Book 1.x configuration of adapgrasp-lite.
#
# The book is never executed by Jupyter Book itself: `adapgrasp notebooks --profile book`
# executes every notebook with papermill into build/notebooks/, and `scripts/book` builds the
# HTML from a staged copy (this file, _toc.yml, book/ and the executed notebooks) with -W.
title: "adapgrasp-lite"
author: "the adapgrasp-lite contributors"
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, build, .venv, "**.ipynb_checkpoints", data, runs, results, src, tests]

execute:
  execute_notebooks: "off"

bibtex_bibfiles:
  - book/references.bib

# Everything the page needs is served from _build/html: no launch or thebe buttons,
# no repository links, MathJax from a local copy (sphinx-mathjax-offline).
launch_buttons:
  notebook_interface: "classic"
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""

repository:
  url: ""

html:
  use_issues_button: false
  use_repository_button: false
  use_edit_page_button: false
  use_download_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: ""
  comments:
    hypothesis: false
    utterances: false

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
  config:
    bibtex_reference_style: author_year
    nb_merge_streams: true
    html_show_sourcelink: false
    html_theme_options:
      # The chapters have no right-hand contents sidebar, so their text column is wide enough for
      # 79-column code and 6.8 in figures (_static/book.css gives the article that room). No page
      # may match two wildcard patterns here: pydata-sphinx-theme warns, and -W fails the build.
      secondary_sidebar_items:
        "book/*": [page-toc]
        "notebooks/*": []
      use_download_button: false
      use_fullscreen_button: false
      search_bar_text: "Search the book"
