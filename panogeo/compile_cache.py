"""JAX's persistent compilation cache for panogeo's kernels: a new process reuses the kernels an earlier one compiled.

Every new process otherwise compiles its kernels again (a few seconds before the first view of a
``pap`` command). One call before the first kernel runs turns the cache on::

    import panogeo
    panogeo.enable_compilation_cache()  # $PANOGEO_COMPILATION_CACHE, else $XDG_CACHE_HOME/panogeo/jax

The folder holds compiled executables; like JAX's own cache it is trusted code, so keep it private
to the user (it is created with mode 0700).
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "PANOGEO_COMPILATION_CACHE"
"""Environment variable: the cache folder, or ``off`` (also ``0``, ``false``, ``no``, ``none``) for no cache."""

OFF_VALUES = ("off", "0", "false", "no", "none")


def default_cache_dir() -> Path | None:
    """The cache folder from `ENV_VAR`, else ``$XDG_CACHE_HOME/panogeo/jax`` (``~/.cache/panogeo/jax``); None when the variable says off."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env.lower() in OFF_VALUES:
        return None
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(base).expanduser() if base else Path.home() / ".cache") / "panogeo" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default `default_cache_dir`).

    Every compiled kernel is written, however short its compile (JAX's default skips compiles under
    one second, which on CPU is most of panogeo's kernels), so a second process with the same
    shapes compiles nothing. Call it before the first kernel runs; called later it still applies
    to kernels compiled from then on. Returns the folder, or None when `ENV_VAR` is ``off``
    and no ``path`` is given (nothing is changed then).

    Raises:
      ValueError: ``path`` exists and is not a folder, or cannot be created.
    """
    import jax

    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"compilation cache folder {str(folder)!r} cannot be created: {e}") from None
    if not folder.is_dir():
        raise ValueError(f"compilation cache folder {str(folder)!r} is not a folder")
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _reset_jax_cache_state()
    return folder


def disable_compilation_cache() -> None:
    """Stop reading and writing the persistent cache in this process."""
    import jax

    jax.config.update("jax_compilation_cache_dir", None)
    _reset_jax_cache_state()


def _reset_jax_cache_state() -> None:
    # JAX decides once per process, at its first compile, whether (and where) the cache is used.
    from jax._src import compilation_cache

    compilation_cache.reset_cache()


__all__ = ["ENV_VAR", "default_cache_dir", "disable_compilation_cache", "enable_compilation_cache"]
