import atexit
import os
import shutil
import tempfile

import numpy as np
import pytest

# The studies run serially in the unit tests unless a test asks for a cluster
# (tests/test_parallel.py checks that a cluster gives the serial numbers).
os.environ.setdefault("IIIR_SCHEDULER", "serial")
# A model's preparation is kept for the session in a folder of its own (never the user's
# cache), so that a model is worked out once, not in every test that registers against it;
# tests/registration/test_prepared.py points it elsewhere, or turns it off, where it tests it.
os.environ["IIIR_CACHE_DIR"] = tempfile.mkdtemp(prefix="iiir-test-models-")
atexit.register(shutil.rmtree, os.environ["IIIR_CACHE_DIR"], True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
