"""Built-in case runs shared by the test modules (each run once per session)."""

import functools

import jax

import jaxpd


@functools.cache
def case_run(name: str, case: int, model: str = "pd", dtype: str = "float32") -> jaxpd.Result:
    """``jaxpd.run`` of a built-in case; float64 runs enable 64-bit JAX for their duration."""
    if dtype == "float64":
        with jax.enable_x64(True):
            return jaxpd.run(jaxpd.get_case(name, case=case, model=model, dtype=dtype), progress=False)
    return jaxpd.run(jaxpd.get_case(name, case=case, model=model, dtype=dtype), progress=False)
