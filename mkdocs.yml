# The documentation site: `make docs` builds docs/ into build/site (mkdocs build --strict; tests/test_docs.py checks
# that every page is in the nav and every relative link resolves).
site_name: plir-twin
site_description: A MuJoCo digital twin and experiment harness for the power line inspection robot of Rowell (2012)
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Overview: index.md
  - The main job: demo.md
  - Scenarios: scenarios.md
  - The model: model.md
  - Trajectories and the ID model: trajectories.md
  - The closed loop: closed-loop.md
  - Planning: planning.md
  - Optimisation: optimisation.md
  - Cost landscapes: landscapes.md
  - Ensembles: ensembles.md
  - The manoeuvre library: manoeuvre-library.md
  - Identification: identification.md
  - The environment: environment.md
  - The Python library: library.md
  - Experiments and benchmarks: experiments.md
  - Command reference: commands.md
  - Development: development.md
