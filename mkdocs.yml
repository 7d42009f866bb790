site_name: aactool
site_description: Automatic Actor-Critic (AAC) for continuous control, as a command-line tool and Python library
docs_dir: docs
exclude_docs: |
  hooks.py
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo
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
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
hooks:
  - docs/hooks.py
validation:  # --strict turns each of these warnings into a failed build
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started:
      - Install: getting-started/install.md
      - Quickstart: getting-started/quickstart.md
      - Concepts: getting-started/concepts.md
  - Guides:
      - Operations research: guides/operations-research.md
      - Training: guides/training.md
      - The run directory: guides/run-directory.md
      - Evaluate and export: guides/evaluate-export.md
      - Algorithms and presets: guides/algorithms.md
      - Tracking: guides/tracking.md
      - Cluster (Ray): guides/cluster.md
      - Precision and threads: guides/precision.md
      - Reliability: guides/reliability.md
  - Domains:
      - OR-Gym (newsvendor, inventory): domains/orgym.md
      - Industrial Benchmark: domains/industrial-benchmark.md
      - DeepMind Control: domains/dmc.md
      - Lot sizing (template): domains/lot-sizing.md
      - Writing a plugin: domains/writing-a-plugin.md
  - Reference:
      - CLI: reference/cli.md
      - Config fields: reference/config.md
      - Python API: reference/api.md
  - Results:
      - Paper tables: results/paper.md
      - Ablations: results/ablations.md
      - Performance: results/performance.md
      - SAC beside SB3: results/sac-reference.md
  - Development:
      - Architecture: development/architecture.md
      - Performance log: development/performance-log.md
      - Testing: development/testing.md
