"""Console scripts of the installed package (``[project.scripts]`` in pyproject.toml).

``formation-train`` is ``python train.py`` (:func:`agents.train.main`) and ``formation-evaluate``
is ``python -m agents.evaluate`` (:func:`agents.evaluate.main`); both run from any folder, with
the recipes and named scenarios read from the installed package. The ``main`` functions return
their summary dict, which the console-script wrapper would pass to ``sys.exit`` (printing it and
exiting with status 1); these wrappers return 0 instead. Each passes its own name as the
``prog`` of ``--help`` and the usage line.
"""

from __future__ import annotations


def train(argv: list[str] | None = None) -> int:
    """``formation-train``: train an agent (``formation-train --help``)."""
    from agents.train import main

    main(argv)
    return 0


def evaluate(argv: list[str] | None = None) -> int:
    """``formation-evaluate``: evaluate a run folder or a controller
    (``formation-evaluate --help``)."""
    from agents.evaluate import main

    main(argv, prog="formation-evaluate")
    return 0
