"""Experiment knobs on the on-board estimator's trust gate, shared by ``scripts/time_split.py`` and
``scripts/estimate_health.py``: what a looser gate would buy in time (the first) and cost in error (the second).

They replace private constants of :mod:`minik_env.estimation` for the running process; they are not env settings:

- ``--trust-floor M`` (m): the floor on a trusted pair's standard deviation (``_TRUST_FLOOR``, 0.07 m);
- ``--lever-arm M`` (m): the lever that turns a pair fit's rotation variance into its position variance
  (``_LEVER_ARM``, 3 m; :class:`minik_env.estimation.Weighting`), which dominates the variance the gate tests while
  the robots turn in place.

Both are refused unless finite and > 0, before any episode runs.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from minik_env import estimation  # noqa: E402

KNOBS = {"trust_floor": ("_TRUST_FLOOR", "m: the estimator's trust floor for this run (0.07 m)"),
         "lever_arm": ("_LEVER_ARM", "m: the estimator's lever arm of the rotation variance for this run (3 m)")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    for name, (_, text) in KNOBS.items():
        parser.add_argument("--" + name.replace("_", "-"), type=float, help=text)


def apply(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Check every knob given (``parser.error`` on a bad one, before any is set), then set them."""
    given = {name: getattr(args, name) for name in KNOBS if getattr(args, name) is not None}
    for name, value in given.items():
        if not (math.isfinite(value) and value > 0):
            parser.error(f"--{name.replace('_', '-')} must be a finite number > 0 (metres), got {value}")
    for name, value in given.items():
        setattr(estimation, KNOBS[name][0], value)
