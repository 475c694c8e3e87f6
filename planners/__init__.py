"""perchbench planners (plug-ins registered through entry points)."""
