site_name: auvjax
site_description: JAX-vectorised batch simulator of adaptive neural containment control of networked AUVs (Peng et al. 2015)
docs_dir: docs

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - The model: model.md
  - The simulator: simulator.md
  - Command reference: cli.md
  - Sweeps: sweeps.md
  - Model extensions: extensions.md
  - Studies: studies.md
  - Gain tuning: tuning.md
  - The result store: store.md
  - Extending auvjax: extending.md
  - Performance: performance.md
  - API reference: api.md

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

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - js/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
