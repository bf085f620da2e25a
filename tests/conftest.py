import jax
import pytest


@pytest.fixture
def x64():
    """Run a test with 64-bit JAX, restoring the previous setting afterwards."""
    with jax.enable_x64(True):
        yield
