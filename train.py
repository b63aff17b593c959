"""Train an agent: ``python train.py --algo sac`` (see ``python train.py --help``).

Thin entry point: the CLI is :mod:`agents.train` (its parser :mod:`agents.train_args`, the run's
plan :mod:`agents.experiment`, run folders :mod:`agents.run_folder`, the session
:mod:`agents.session`).
"""

from agents.train import main

if __name__ == "__main__":
    main()
