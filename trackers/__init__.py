"""perchbench trackers (plug-ins registered through entry points)."""
