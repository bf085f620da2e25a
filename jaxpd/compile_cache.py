"""JAX's persistent compilation cache, as the ``jaxpd`` command uses it.

A jaxpd run compiles its stepping loop and a few small programs (damage, observables, the
stable step). XLA's compile takes longer than the run itself for small plates; with the cache
a second run of the same shapes loads the compiled programs from disk instead.

The ``jaxpd`` command turns the cache on by default (``--no-compile-cache`` or
``JAXPD_COMPILE_CACHE=off`` turn it off). Python users call :func:`enable_compile_cache`
themselves: importing jaxpd changes no JAX setting.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Environment variable: a cache directory, or ``off`` (also ``0``, ``no``, ``false``) for none.
ENV = "JAXPD_COMPILE_CACHE"
_OFF = ("off", "0", "no", "false")


def default_cache_dir() -> Path:
    """``$JAXPD_COMPILE_CACHE`` if it names a directory, else ``$XDG_CACHE_HOME/jaxpd/xla``
    (``~/.cache/jaxpd/xla`` without ``XDG_CACHE_HOME``)."""
    given = os.environ.get(ENV, "").strip()
    if given and not cache_disabled_by_env():
        return Path(given).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxpd" / "xla"


def cache_disabled_by_env() -> bool:
    """True when ``$JAXPD_COMPILE_CACHE`` says ``off`` (or ``0``, ``no``, ``false``)."""
    return os.environ.get(ENV, "").strip().lower() in _OFF


def enable_compile_cache(path: str | os.PathLike | None = None) -> Path:
    """Store every compiled XLA program of this process in ``path`` (default
    :func:`default_cache_dir`) and load it from there next time; returns the directory.

    Sets JAX's ``jax_compilation_cache_dir`` and caches programs however short their compile
    (JAX's default skips those under 1 s, which are most of a small run's). Entries are keyed by
    the program, its shapes and dtypes, the jax/jaxlib version and the device, so a stale entry
    is never used. Delete the directory to clear it.
    """
    import jax

    directory = Path(path).expanduser() if path is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return directory
