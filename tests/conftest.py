import os

import jax
import pytest

# the CLI keeps compiled programs on disk by default; the tests call it in-process, where that
# would switch the cache on for every later test (tests/test_cli.py checks the cache itself)
os.environ["JAXPD_COMPILE_CACHE"] = "off"


@pytest.fixture
def x64():
    """Run a test with 64-bit JAX, restoring the previous setting afterwards."""
    with jax.enable_x64(True):
        yield
