"""Train an agent: ``python train.py --algo sac`` (see ``python train.py --help``).

Thin entry point; the CLI, run folders, callbacks and resume live in :mod:`agents.train`.
"""

from agents.train import main

if __name__ == "__main__":
    main()
