"""The plug-in registry: planners and trackers are found through entry points.

Groups ``perchbench.planners`` and ``perchbench.trackers``; the built-ins are registered the same way in
perchbench's own ``pyproject.toml``, so a third-party package adds one with one line of its own.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from perchbench.errors import UserInputError

PLANNER_GROUP = "perchbench.planners"
TRACKER_GROUP = "perchbench.trackers"


def _entry_points(group: str) -> dict:
    return {ep.name: ep for ep in entry_points(group=group)}


def planner_names() -> list[str]:
    return sorted(_entry_points(PLANNER_GROUP))


def tracker_names() -> list[str]:
    return sorted(_entry_points(TRACKER_GROUP))


def default_tracker_names() -> list[str]:
    """The trackers a run flies when none is named: every one that pairs with any planner and does not
    ask to be named (``Tracker.in_default_runs``: ``nmpc``, which solves an optimal control problem per
    flight and tick)."""
    out = []
    for name in tracker_names():
        cls = tracker_class(name)
        if getattr(cls, "requires_planner", None) is None and getattr(cls, "in_default_runs", True):
            out.append(name)
    return out


def _load(group: str, name: str, kind: str):
    eps = _entry_points(group)
    if name not in eps:
        raise UserInputError(f"unknown {kind} '{name}'; allowed: {', '.join(sorted(eps)) or '(none installed)'}")
    cls = eps[name].load()
    cls.name = name
    return cls


def planner_class(name: str):
    """The planner class registered as ``name``."""
    return _load(PLANNER_GROUP, name, "planner")


def tracker_class(name: str):
    """The tracker class registered as ``name``."""
    return _load(TRACKER_GROUP, name, "tracker")
