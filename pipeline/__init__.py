"""homegrasp pipeline: engine, executors, store bookkeeping, checker and CLI."""

__version__ = "0.1.0"
