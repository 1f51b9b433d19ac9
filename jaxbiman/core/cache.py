"""JAX's persistent compilation cache for jaxbiman's programs: a second run of the same
program (a notebook re-run, a sweep resumed) loads it from disk instead of compiling again."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["default_cache_dir", "use_compilation_cache"]


def default_cache_dir() -> Path:
    """``$JAXBIMAN_CACHE``, else ``~/.cache/jaxbiman/xla``: where the command line keeps it."""
    return Path(os.environ.get("JAXBIMAN_CACHE", Path.home() / ".cache" / "jaxbiman" / "xla"))


def use_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Keep compiled programs in ``path`` (default :func:`default_cache_dir`) from now on, for
    this process: every jitted jaxbiman function (and any other) that takes over a second to
    compile is stored there and loaded by later runs. It sets JAX's
    ``jax_compilation_cache_dir``, a process-wide option, which is why importing jaxbiman
    never does it; call it once after ``import jax``. Returns the folder."""
    import jax

    folder = Path(path) if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder
