"""Exceptions shared across perchbench.

``UserInputError`` is for bad input (unknown names, bad numbers, malformed files): the CLI prints its
message as one line and exits with status 2. ``PlanFailed`` is raised by a planner that cannot produce a
plan for one launch; the harness turns it into a ``plan_failed`` result row and goes on.
"""


class UserInputError(ValueError):
    """Bad input from the user; the message names what is wrong and what is allowed."""


class PlanFailed(RuntimeError):
    """A planner could not produce a plan for this launch; ``str(err)`` goes to the ``detail`` column."""
