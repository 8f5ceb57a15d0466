import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from tests.jit_cache import build_cold_cache

# CI runs the property tests with more examples than a developer's quick loop does.
settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "dev", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def cold_jit_cache(tmp_path_factory) -> Path:
    """A JIT cache built once by a cold process (``tests.jit_cache``): the cache's tests read
    it, an install under a prefix starts from a copy of it (compiling cold twice took 35 s)."""
    return build_cold_cache(tmp_path_factory.mktemp("numba-cache"))
