"""perchbench: benchmark trajectory planners for quadrotors perching on vertical walls.

Data path (one module per step)::

    launches -> planners (Trajectory) -> trackers -> plant -> contact -> metrics -> harness -> reports

Conventions (frames, signs, units) are in ``docs/conventions.md``; every module follows them.
"""

__version__ = "0.1.0"


_API = {"run": "perchbench.api", "fly": "perchbench.api", "load": "perchbench.results_schema"}
"""The Python API (``docs/api.md``), imported on first use so that ``import perchbench`` and the CLI stay light:
``perchbench.run`` and ``perchbench.fly`` (:mod:`perchbench.api`), ``perchbench.load``
(:func:`perchbench.results_schema.load`)."""


def __getattr__(name: str):
    if name in _API:
        import importlib
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'perchbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
