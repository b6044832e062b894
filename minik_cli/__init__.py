"""The ``minik`` command line, on top of every other package (``minik_env`` imports nothing from here)."""

from minik_cli.commands import build_parser, main

__all__ = ["build_parser", "main"]
