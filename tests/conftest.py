"""Test-wide settings: property tests draw the same examples on every run (a failure reproduces, CI does not flake
on a new draw); set HYPOTHESIS_PROFILE=explore to search afresh."""

import os

from hypothesis import settings

settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
