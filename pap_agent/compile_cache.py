"""The ``pap`` commands' use of JAX's persistent compilation cache (`panogeo.compile_cache`).

Every ``pap`` command turns the cache on before its first kernel, in ``$PANOGEO_COMPILATION_CACHE``
or else ``$XDG_CACHE_HOME/panogeo/jax`` (``~/.cache/panogeo/jax``), so a second command on panoramas
and views of the sizes an earlier one used skips the compiles (seconds before the first view).
``--compilation-cache DIR`` picks another folder and ``--no-compilation-cache`` (or
``PANOGEO_COMPILATION_CACHE=off``) turns it off; both are accepted anywhere on any ``pap`` command line.
"""

from __future__ import annotations

from pathlib import Path

from .preflight import ArgError

FLAG, NO_FLAG = "--compilation-cache", "--no-compilation-cache"
HELP = (f"{FLAG} DIR: keep compiled JAX kernels in DIR (default: $PANOGEO_COMPILATION_CACHE, else "
        f"$XDG_CACHE_HOME/panogeo/jax); {NO_FLAG}: compile everything afresh. Any pap command.")


def pop_options(argv: list[str]) -> tuple[list[str], Path | bool | None]:
    """``argv`` without the cache options, and the setting: a folder, False (off) or None (the default)."""
    rest, setting, i = [], None, 0
    while i < len(argv):
        a = argv[i]
        if a == "--":  # what follows is positional
            rest += argv[i:]
            break
        if a == NO_FLAG:
            setting = False
        elif a == FLAG or a.startswith(FLAG + "="):
            value = a.split("=", 1)[1] if "=" in a else (argv[i + 1] if i + 1 < len(argv) else "")
            i += 0 if "=" in a else 1
            if not value.strip():
                raise ArgError(f"{FLAG} needs a folder")
            setting = Path(value)
        else:
            rest.append(a)
        i += 1
    return rest, setting


def apply(setting: Path | bool | None) -> Path | None:
    """Turn the cache on (default folder or ``setting``) or leave it off (``False``); returns the folder used."""
    import panogeo as pg

    if setting is False:
        return None
    try:
        return pg.enable_compilation_cache(setting if isinstance(setting, Path) else None)
    except ValueError as e:
        raise ArgError(f"{FLAG}: {e}") from None


__all__ = ["FLAG", "HELP", "NO_FLAG", "apply", "pop_options"]
