# The optformation docs site: `python -m mkdocs build --strict` (into site/, git-ignored);
# `python -m mkdocs serve` to preview.  Needs the `docs` extra: pip install -e ".[docs]".
# tests/test_docs.py builds it with --strict, so a broken reference or a missing page fails the suite.
site_name: optformation
site_description: >-
  Optimisation-centric formation planning for multi-agent systems of elliptical agents:
  exact geometry, exact mapping, safe formation control and reconfiguration,
  measured against the heuristics of the thesis they supersede.
docs_dir: docs
site_dir: site
strict: true

exclude_docs: |
  *.py
  /_ext/
  __pycache__/

# pages the hooks add to the nav themselves (docs/_ext/hooks.py: on_nav)
not_in_nav: |
  /notebooks/*.ipynb
  /api/optformation*.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

theme:
  name: material
  font: false            # no web fonts: the site reads the same offline
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/weather-night, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/weather-sunny, name: Light mode}

hooks:
  - docs/_ext/hooks.py

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Problem files: problem-files.md
  - Commands: commands.md
  - Sweeps: sweeps.md
  - Goal navigation: navigation.md
  - Gallery: figures.md
  - Notebooks: notebooks/index.md     # the hook adds every notebooks/*.ipynb of the checkout
  - Thesis notes: thesis-notes.md
  - API reference: api/index.md      # the hook adds one page per public module, by layer

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocs-jupyter:
      execute: false          # the test suite executes the notebooks (tests/test_notebooks.py)
      include: ["*.ipynb"]
      ignore: ["*.md", "*.py"]
      cache: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/_ext/griffe_rst.py:RstToMarkdown
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            show_source: false
            show_if_no_docstring: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
