"""Exceptions shared across perchbench.

``UserInputError`` is for bad input (unknown names, bad numbers, malformed files): the CLI prints its
message as one line and exits with status 2. ``RunFault`` is for a fault during a run (a full disk, a
lost permission, a worker process that died): the rows computed before it are safe in ``results.csv``,
the CLI prints one line and exits with status 1, and ``--resume`` finishes the run. ``PlanFailed`` is
raised by a planner that cannot produce a plan for one launch; the harness turns it into a
``plan_failed`` result row and goes on.
"""


class UserInputError(ValueError):
    """Bad input from the user; the message names what is wrong and what is allowed."""


class RunFault(RuntimeError):
    """A run stopped by a fault of its environment; the message says what is safe and how to go on."""


class PlanFailed(RuntimeError):
    """A planner could not produce a plan for this launch; ``str(err)`` goes to the ``detail`` column."""
