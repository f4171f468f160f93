site_name: phalanx
site_description: Secure leader-follower formations of nonholonomic mobile robots under deception attacks
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Using phalanx from Python: python.md
  - Reinforcement learning (Gymnasium): env.md
  - Controllers, plants and signals of your own: plugins.md
  - Architecture: architecture.md
  - Scenario files: scenario-format.md
  - Results and metrics: results.md
  - Sweeps: sweeps.md
  - When things go wrong: robustness.md
  - Interactive reports: report.md
  - Foxglove and rerun (export): export.md
  - Equations to code: equations.md
  - Conventions: conventions.md
  - Hardening the secure controller: hardening.md
  - Worst-case attacks: attacks.md
  - Attack detection on board: detection.md
  - Safe formations: safety.md
  - Robots as they are built: hardware.md
  - Robots as processes on a network (fleet): fleet.md
  - The robot as a MuJoCo body (draft): mujoco.md
  - Findings: findings.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            docstring_style: google
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
