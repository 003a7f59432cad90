"""The robot side: `taskctl robot`, the process that drives a simulated or real arm."""
