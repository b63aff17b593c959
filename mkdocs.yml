# The documentation site: `pip install -c constraints.txt -e ".[docs]" && mkdocs serve`.
# tests/test_docs.py runs `mkdocs build --strict`; the validation settings below make a broken
# link, a broken anchor or a page missing from `nav` a warning, so strict mode fails on them.
site_name: formation-env
site_description: A 6-DOF spacecraft formation flying Gymnasium environment and its training
docs_dir: docs
# build/ is ignored by git (.gitignore), so `mkdocs build` leaves no untracked folder.
site_dir: build/site
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

nav:
  - Home: index.md
  - Installation: installation.md
  - Model and physics:
      - Physics: physics.md
      - The model document: model.md
      - Validation: validation.md
      - Speed: speed.md
      - GPU batch core (torch): gpu.md
  - Environments:
      - Formation6DOF-v0: environment.md
      - Configuration reference: config.md
      - Goal-conditioned (FormationGoal6DOF-v0): goal.md
      - Several followers (FormationMulti6DOF): multi.md
      - Docking (FormationDock6DOF-v0): docking.md
      - Docking configuration: docking_config.md
  - Training:
      - Training and evaluation: training.md
      - Fuel floor and MPC: fuel.md
      - Offline-RL datasets (Minari): datasets.md
  - Results:
      - Overview: results/index.md
      - Default task: results/default.md
      - Fuel-optimal task: results/fuel-task.md
      - Realistic scenario: results/realistic.md
      - Hard scenario: results/hard.md
      - Goal-conditioned: results/goal-conditioned.md
      - Docking: results/docking.md
      - Model-mismatch ladder: results/ladder.md
      - Near the fuel floor (BC + DAgger): results/near-floor.md
      - "Benchmark tables":
          - "Learning (default task)": results/learning.md
          - "Hard scenario, SAC": results/hard_sac.md
          - "Goal env, SAC + HER": results/goal.md
          - "Goal env, PPO": results/goal_ppo.md
