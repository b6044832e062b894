"""The benchmark: suites of tasks, a parallel resumable runner (worker processes or Ray tasks; an append-only results
log), metrics with Wilson intervals, tables and plots.

``evaluation.run_suite(suite, controllers, ...)`` runs every controller on the same tasks, starts, seeds and noise
levels; ``minik bench`` and ``minik run`` are its command line (see docs/benchmark.md).
"""

from evaluation.runner import run_suite

__all__ = ["run_suite"]
