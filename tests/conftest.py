"""Shared helpers for the tests."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# The compiled kernels make the first example of a property slow; deadlines would only
# measure compilation.
settings.register_profile(
    "neurotrack", deadline=None, suppress_health_check=[HealthCheck.too_slow],
    max_examples=int(os.environ.get("NEUROTRACK_MAX_EXAMPLES", "40")),
)
settings.load_profile("neurotrack")
