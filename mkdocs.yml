# Documentation site of jaxhoist. Build (CI):  mkdocs build --strict --site-dir /tmp/jaxhoist-site
# Preview:  mkdocs serve
site_name: jaxhoist
site_description: Differentiable JAX simulator of parallel (multi-rope) hoists with time-varying rope length
copyright: Copyright &copy; 2026 the jaxhoist developers (MIT licence)
strict: true

docs_dir: docs
# hooks.py is the build hook below, not a page.
exclude_docs: |
  /hooks.py
hooks:
  - docs/hooks.py   # adds ../notebooks/*.ipynb to the pages (no copies in git)

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.highlight
    - content.code.copy
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

# MathJax 3 typesets the \( \) and \[ \] that arithmatex emits (its default delimiters).
extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: true
      cache: false          # the cache would be written to .cache/ inside the repository
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
              warn_missing_types: false   # the code annotates few arguments; types are in the prose
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_symbol_type_heading: true
            show_symbol_type_toc: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn

nav:
  - Home: index.md
  - Model: model.md
  - Consistent formulation: formulation.md
  - Tension equaliser: equaliser.md
  - Guide:
      - Command line: guide/cli.md
  - Notebooks:
      - Paper reproduction: notebooks/paper_reproduction.ipynb
      - Two formulations: notebooks/formulations.ipynb
      - Tolerance design: notebooks/tolerance_design.ipynb
      - Load cases: notebooks/load_cases.ipynb
      - Tension equaliser: notebooks/equaliser.ipynb
  - API reference:
      - api/index.md
      - Model inputs: api/inputs.md
      - Running: api/running.md
      - Analysis: api/analysis.md
      - Reproduction and tools: api/tools.md
      - Internals: api/internals.md
      - Files: api/files.md
  - Changelog: changelog.md
