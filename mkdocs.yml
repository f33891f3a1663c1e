# The documentation site: `make docs` builds it into site/ with warnings as errors,
# `make docs-serve` serves it at http://127.0.0.1:8000. Why MkDocs: docs/about.md.
site_name: edagait_jax
site_description: Biped walking gaits optimized with an Estimation of Distribution Algorithm, in JAX and MuJoCo
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: true

# The raw data and logs under docs/data and docs/benchmarks are copied into the site as they
# are (CSV, JSON, text), so that the pages' links to them work; the few Markdown tables among
# them are built as pages on purpose outside the navigation, reached from the page that cites
# them. Every other page must be in the nav: validation.nav.omitted_files is a warning, and
# strict turns it into an error.
not_in_nav: |
  /data/**
  /benchmarks/**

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
  font: false          # no Google Fonts: the site works offline
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

plugins:
  - search             # a local index, no external service
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]   # the package of this checkout, not an installed copy
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # shapes and units are in the text, types in the signature
            extensions:
              - docs_hooks/griffe_roles.py
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            merge_init_into_class: true
            show_source: false
            show_bases: true
            show_if_no_docstring: false
            filters: ["!^_[^_]"]

hooks:
  - docs_hooks/nav_check.py

extra:
  generator: false     # no "Made with" link in the footer

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

nav:
  - Home: index.md
  - Use it:
      - Install: install.md
      - Quick start: quickstart.md
      - Presets, and how to pick one: presets.md
      - Command line: cli.md
      - Notebooks: notebooks.md
      - On a GPU: gpu.md
      - Several devices: multi_device.md
  - Understand it:
      - The model: model.md
      - The gait: gait.md
      - The objective: objective.md
      - The EDAs: eda.md
      - Robustness: robustness.md
      - A second engine (Drake): transfer.md
      - Architecture: architecture.md
  - The evidence:
      - Results of the studies: results.md
      - Benchmarks: benchmarks.md
      - Reliability: reliability.md
      - Reproducing the paper: reproduction.md
      - The reproduction table: reproduction_table.md
      - Figures and their commands: figures.md
  - API reference:
      - Overview: api/index.md
      - edagait_jax.problem: api/problem.md
      - edagait_jax.search: api/search.md
      - edagait_jax.sections: api/sections.md
      - edagait_jax.loop: api/loop.md
      - edagait_jax.optimize: api/optimize.md
      - edagait_jax.eda: api/eda.md
      - edagait_jax.biped.spec: api/biped.spec.md
      - edagait_jax.biped.model: api/biped.model.md
      - edagait_jax.biped.gait: api/biped.gait.md
      - edagait_jax.biped.kinematics: api/biped.kinematics.md
      - edagait_jax.objective.cost: api/objective.cost.md
      - edagait_jax.objective.zmp: api/objective.zmp.md
      - edagait_jax.objective.constraints: api/objective.constraints.md
      - edagait_jax.objective.metrics: api/objective.metrics.md
      - edagait_jax.objective.bands: api/objective.bands.md
      - edagait_jax.objective.risk: api/objective.risk.md
      - edagait_jax.sim.base: api/sim.base.md
      - edagait_jax.sim.trajectory: api/sim.trajectory.md
      - edagait_jax.sim.precision: api/sim.precision.md
      - edagait_jax.sim.replay: api/sim.replay.md
      - edagait_jax.sim.drake: api/sim.drake.md
      - edagait_jax.sim.contact_match: api/sim.contact_match.md
      - edagait_jax.robots: api/robots.md
      - edagait_jax.robust: api/robust.md
      - edagait_jax.confirm: api/confirm.md
      - edagait_jax.sweep: api/sweep.md
      - edagait_jax.checkpoint: api/checkpoint.md
      - edagait_jax.config: api/config.md
      - edagait_jax.device: api/device.md
      - edagait_jax.runs: api/runs.md
      - edagait_jax.stats: api/stats.md
  - About:
      - About these docs: about.md
      - Changelog: changelog.md
