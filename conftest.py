"""Shared test configuration (the test suite and the doctests of optformation/)."""

import os

import matplotlib

matplotlib.use("Agg")

from hypothesis import settings

settings.register_profile("default", deadline=None, max_examples=100)
settings.register_profile("ci", deadline=None, max_examples=100, derandomize=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
