import os

import numpy as np
import pytest

# The studies run serially in the unit tests unless a test asks for a cluster
# (tests/test_parallel.py checks that a cluster gives the serial numbers).
os.environ.setdefault("IIIR_SCHEDULER", "serial")
# Nothing of a model's preparation is read from or kept on disk unless a test asks for it
# (tests/test_prepared.py): every test works it out as a first run does.
os.environ["IIIR_CACHE_DIR"] = "off"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
