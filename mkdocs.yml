site_name: advantage
site_description: Reinforcement learning from the lecture notes, correct, fast and safe, on real Gymnasium environments.
repo_name: advantage
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - search.suggest
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Your own env, encoder and memory: guides/your-own-env.md
      - Presets, --set and config files: guides/configuration.md
      - Checkpoints and resume: guides/checkpoints.md
      - The security model: guides/security.md
      - Atari, PointNav, BabyAI and curiosity: guides/fields.md
      - DD-PPO on one machine and on two: guides/ddppo.md
      - Many agents and self-play: guides/multi-agent.md
      - Env worker processes: guides/env-workers.md
      - Callbacks: guides/callbacks.md
      - Experiment trackers: guides/trackers.md
      - ONNX export, tuning and comparing runs: guides/export-and-tuning.md
  - Concepts:
      - The algorithms: concepts/algorithms.md
      - Observations and networks: concepts/networks.md
      - The vector env and the return estimators: concepts/vector-env.md
      - The layout of the code: concepts/layout.md
  - Reference:
      - The command line: reference/command-line.md
      - The Python API: reference/api.md
  - Benchmarks: benchmarks.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            separate_signature: true
            show_signature_annotations: true
            members_order: source
            docstring_style: sphinx
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
