"""perchbench: benchmark trajectory planners for quadrotors perching on surfaces.

Data path (one module per step)::

    launches -> planners (Trajectory) -> trackers -> plant -> contact -> metrics -> harness -> reports

Conventions (frames, signs, units) are in ``docs/conventions.md``; every module follows them.
"""

__version__ = "0.1.0"


_API = {"run": "perchbench.api", "fly": "perchbench.api", "suite": "perchbench.api", "load": "perchbench.results_schema"}
"""The Python API (``docs/api.md``), imported on first use so that ``import perchbench`` and the CLI stay light:
``perchbench.run``, ``perchbench.fly`` and ``perchbench.suite`` (:mod:`perchbench.api`), ``perchbench.load``
(:func:`perchbench.results_schema.load`)."""


def __getattr__(name: str):
    if name in _API:
        import importlib
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'perchbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])


_MOVED = {f"perchbench.{m}": f"perchbench.problem.{m}" for m in ("vehicle", "scenario", "launches", "task", "contact")}
"""Modules that live in a sub-package; their old names stay importable (plugins written against them)."""


class _MovedModuleFinder:
    """Imports ``perchbench.<old name>`` as the module it moved to (the same module object)."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name not in _MOVED:
            return None
        import importlib.util
        return importlib.util.spec_from_loader(name, _MovedModuleFinder)

    @staticmethod
    def create_module(spec):
        import importlib
        return importlib.import_module(_MOVED[spec.name])

    @staticmethod
    def exec_module(module):
        """The module is already executed under its new name."""


import sys as _sys  # noqa: E402

_sys.meta_path.append(_MovedModuleFinder)
