"""The integration fixtures (procs, clients) live in _taskctl_net; pytest finds them here."""

from _taskctl_net import clients, procs

__all__ = ["clients", "procs"]
