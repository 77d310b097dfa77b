import os

import numpy as np
import pytest

# The studies run serially in the unit tests unless a test asks for a cluster
# (tests/test_parallel.py checks that a cluster gives the serial numbers).
os.environ.setdefault("IIIR_SCHEDULER", "serial")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
