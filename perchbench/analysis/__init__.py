"""Stability analysis of the trackers with python-control (``perchbench analyze``).

* :mod:`perchbench.analysis.loops`: linearised loop models of each loop of a tracker about hover and
  about the perch attitude, with the scenario's motor lag and actuation delay (Pade);
* :mod:`perchbench.analysis.margins`: gain, phase and disk margins, crossover and bandwidths;
* :mod:`perchbench.analysis.design`: ``pd-geometric`` gains derived from stated design targets;
* :mod:`perchbench.analysis.report`: Bode plots (PNG) and the Markdown summary ``analysis.md``.

The method and the numbers for the shipped gains are in ``docs/analysis.md``.
"""

from perchbench.analysis.loops import AnalysisSettings, Loop, LoopContext, tracker_loops
from perchbench.analysis.margins import LoopMargins, loop_margins

__all__ = ["AnalysisSettings", "Loop", "LoopContext", "LoopMargins", "loop_margins", "tracker_loops"]
