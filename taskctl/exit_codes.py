"""Exit codes of every taskctl command (uvicorn's STARTUP_FAILURE is 3)."""

EXIT_OK = 0
"""Success."""
EXIT_NOT_CONVERGED = 1
"""Ran, but did not reach its goal (or nobody answered)."""
EXIT_BAD_INPUT = 2
"""Bad input: a robot file, a flag, a config file."""
EXIT_STARTUP_FAILURE = 3
"""Could not start: no Zenoh peer, a port in use, another controller holds the robot."""
EXIT_FORCED = 130
"""A second SIGINT forced the exit."""
