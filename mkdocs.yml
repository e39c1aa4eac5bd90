# The ccsbench documentation site: `mkdocs build --strict` (CI) or `mkdocs serve` (requirements/docs.txt).
# The pages are the Markdown files of docs/ as they read on the repository; docs/api/ holds the API
# reference, generated from the docstrings by mkdocstrings. The site is built into site/ (git-ignored).
site_name: ccsbench
site_description: A benchmark for planning under uncertainty in geological CO2 storage
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  *.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: teal
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles  # :func:`x` in docstrings becomes `x`
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: public  # the names in each module's __all__ (tests/test_public_api.py)
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            heading_level: 2
validation:
  omitted_files: info  # a new page not yet in the nav is still built (and linked from its neighbours)
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: README.md
  - Getting started:
      - Concepts: concepts.md
      - Installing and using the model: install.md
      - "Tutorial: your own solver": tutorial.md
      - Solver API: solver-api.md
  - The benchmark:
      - The CCS POMDP: ccs-pomdp.md
      - The published variants: variants.md
      - The physics kit: physics-kit.md
      - The leaderboard: leaderboard.md
      - Reliability: reliability.md
      - Calibration of the beliefs: calibration.md
      - The Gymnasium environment: gym.md
      - Pictures: pictures.md
      - Architecture: architecture.md
  - Reference:
      - CLI: cli.md
      - "API: ccsbench_core": api/core.md
      - "API: leaderboard": api/leaderboard.md
      - Changelog: changelog.md
