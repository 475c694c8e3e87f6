"""perchbench: benchmark trajectory planners for quadrotors perching on vertical walls.

Data path (one module per step)::

    launches -> planners (Trajectory) -> trackers -> plant -> contact -> metrics -> harness -> reports

Conventions (frames, signs, units) are in ``docs/conventions.md``; every module follows them.
"""

__version__ = "0.1.0"


def load(out_dir):
    """A results folder's ``results.csv`` as a typed ``pandas.DataFrame`` (one row per launch x
    planner x tracker x scenario; see ``docs/results.md``)::

        import perchbench
        df = perchbench.load("runs/<folder>")
        df.groupby(["planner", "tracker", "scenario"]).success.mean()
    """
    from perchbench.results_schema import load as _load
    return _load(out_dir)


def run(*args, **kwargs):
    """Every planner x tracker x scenario on the same seeded launches, as a typed DataFrame
    (:func:`perchbench.api.run`; ``docs/api.md``)."""
    from perchbench.api import run as _run
    return _run(*args, **kwargs)


def fly(*args, **kwargs):
    """One launch planned and flown: its plan, log (a DataFrame per plant step) and metrics
    (:func:`perchbench.api.fly`; ``docs/api.md``)."""
    from perchbench.api import fly as _fly
    return _fly(*args, **kwargs)
