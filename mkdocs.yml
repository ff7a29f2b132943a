# The documentation site: `make docs` (warnings are errors: a broken link or reference fails)
site_name: autarep-hw
site_description: SMC/PBC with disturbance observers for the AUTAREP arm, simulated or on a bench
docs_dir: docs
site_dir: out/site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The experiment file: experiment-file.md
  - The command line: cli.md
  - The dashboard: dashboard.md
  - The paper, reproduced: reproduction.md
  - The simulated arm: simulation.md
  - Calibration: calibration.md
  - Safety: safety.md
  - Rates: rates.md
  - Real time: realtime.md
  - The bench:
      - Servo bridge and HIL: serial.md
      - The protocol: protocol.md
      - CAN drives: can.md
      - Firmware: firmware.md
  - Benchmarks: benchmarks.md
  - Python API: api.md
  - Changelog: changelog.md
exclude_docs: |
  bad_inputs/
  figures/*.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
