"""The ``minik`` command line, on top of every other package (``minik_env`` imports nothing from here)."""

from minik_cli.main import main

__all__ = ["main"]
