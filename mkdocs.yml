site_name: cmffc
site_description: Compliance model following force control for position-controlled industrial robots
repo_name: cmffc
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
hooks:
  - tools/docs_hooks.py
nav:
  - Getting started: index.md
  - The paper, equation by equation: paper.md
  - Scenario files: scenarios.md
  - Parameter studies: studies.md
  - Contact on any object: contact.md
  - The robot model: robot.md
  - Polishing along a surface: polishing.md
  - The force/torque sensor: sensor.md
  - Safety: safety.md
  - KUKA RSI on a real robot: rsi.md
  - Examples: examples.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API reference:
      - Robot and state: reference/robot.md
      - Controllers: reference/control.md
      - Servos, plant and simulation: reference/simulate.md
      - Scenarios: reference/scenario.md
      - Results and analysis: reference/results.md
      - Parameter studies: reference/sweep.md
      - Contact analysis and tuning: reference/contact.md
      - Force/torque sensor: reference/sensor.md
      - RSI: reference/rsi.md
