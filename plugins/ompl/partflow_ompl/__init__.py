"""OMPL-based joint-space motion planning for partflow (RRTConnect + OMPL's path simplifier)."""
