"""perchbench: benchmark trajectory planners for quadrotors perching on vertical walls.

Data path (one module per step)::

    launches -> planners (Trajectory) -> trackers -> plant -> contact -> metrics -> harness -> reports

Conventions (frames, signs, units) are in ``docs/conventions.md``; every module follows them.
"""

__version__ = "0.1.0"
