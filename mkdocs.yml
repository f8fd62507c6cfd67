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
  - Latency of robot interfaces: latency.md
  - KUKA RSI on a real robot: rsi.md
  - ABB EGM on a real robot: egm.md
  - Universal Robots over RTDE: ur.md
  - Any arm on ROS 2: ros2.md
  - Two plants, cmffc's and MuJoCo's: plants.md
  - Both plants on the whole grid: plants-grid.md
  - 3-D recordings with rerun: recordings.md
  - Examples: examples.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - Contributing (tests and CI): contributing.md
  - API reference:
      - Model: reference/model.md
      - World: reference/world.md
      - Control: reference/control.md
      - Sim: reference/sim.md
      - Analysis: reference/analysis.md
      - Drivers: reference/drivers.md
      - Scenario: reference/scenario.md
      - Studies: reference/studies.md
extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
