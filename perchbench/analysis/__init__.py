"""Stability analysis of the trackers with python-control (``perchbench analyze``).

* :mod:`perchbench.analysis.loops`: linearised loop models of each loop of a tracker about hover and
  about the perch attitude, with the scenario's motor lag and actuation delay (Pade);
* :mod:`perchbench.analysis.margins`: gain, phase and disk margins, crossover and bandwidths;
* :mod:`perchbench.analysis.design`: ``pd-geometric`` gains derived from stated design targets;
* :mod:`perchbench.analysis.gain_cache`: designed gains kept on disk, keyed by everything they depend on;
* :mod:`perchbench.analysis.report`: Bode plots (PNG) and the Markdown summary ``analysis.md``.

The method and the design are in ``docs/analysis.md``; ``perchbench analyze`` prints the margins of the
gains you have (the tables measured for the shipped gains: ``docs/notes/2026-12-25-analysis-history.md``).
"""

import importlib

_EXPORTS = {"AnalysisSettings": "loops", "Loop": "loops", "LoopContext": "loops", "tracker_loops": "loops",
            "LoopMargins": "margins", "loop_margins": "margins"}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # Loaded on first use: both modules import python-control (~1.5 s), which a run whose tracker gains
    # come from the cache never needs.
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"perchbench.analysis.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'perchbench.analysis' has no attribute {name!r}")
