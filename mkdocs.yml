site_name: lstdmu
site_description: Batch, off-policy, model-free apprenticeship learning (LSTD-mu and LSPI)
docs_dir: docs
site_dir: site
strict: true
# the README is the home page (hooks/readme.py adds it and rewrites its docs/ links)
hooks:
  - docs/hooks/readme.py
exclude_docs: |
  hooks/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Command line: cli.md
  - Algorithms: algorithms.md
  - Data: data.md
  - The learnt reward: reward.md
  - Conventions: conventions.md
  - Quality: quality.md
  - Quality report: quality/report.md
  - Peers on the control tasks: quality/peers/README.md
  - Reproducing the paper: reproduction.md
  - Reproduction report: reproduction/report.md
  - Mountain-car report: reproduction/mountaincar/report.md
  - Architecture: architecture.md
  - API reference:
      - Core: api/index.md
      - IRL: api/irl.md
      - Data and features: api/data.md
      - Experiments and the rest: api/more.md
  - Changelog: changelog.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - tables
  - toc:
      permalink: true
