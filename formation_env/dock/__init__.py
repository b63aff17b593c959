"""FormationDock6DOF-v0: a 6-DOF docking task on a held, inertially fixed or tumbling target,
with an approach corridor, a keep-out sphere, a closing-speed limit and a run-time-assurance
shield (docs/docking.md).

* :mod:`.config` -- :class:`~formation_env.dock.config.DockConfig` and its sections;
* :mod:`.batch` -- the batched step (start states, sub-step checks, reward, observation);
* :mod:`.shield` -- the run-time-assurance filter (inside the batch, and as a wrapper);
* :mod:`.envs` -- the single env, the vector env and the SB3 VecEnv.

The task's definitions (geometry, constraints, contact, reward terms, observation) are
:mod:`formation_env.task.docking` and :mod:`formation_env.task.docking_terms`.
"""
