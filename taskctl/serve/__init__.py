"""The controller daemon `taskctl serve`: its configuration, safety envelope and loop."""
