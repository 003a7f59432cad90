"""Shared by the daemons: signals, tick scheduling, real-time priority, problem logs."""
