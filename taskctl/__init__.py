"""taskctl: a task-priority controller service for serial manipulators."""

__version__ = "0.1.0"

__all__ = ["__version__"]
