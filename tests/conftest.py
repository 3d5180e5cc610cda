"""Strict numerics for every test: float64 and no implicit rank promotion; and one on-disk
compile cache (`wmrjax._infra.compile_cache`) for every test process of a checkout."""

import os

import jax

from wmrjax._infra.compile_cache import enable_compile_cache

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


def pytest_configure(config):
    """Keep compiled programs in .pytest_cache/d/jax-compile (`pytest --cache-clear`
    empties it), or in $WMRJAX_CACHE_DIR where that is set: a program that another test,
    another xdist worker or the plain run before the slow one compiled is loaded, not
    compiled again. The variable is exported, so a command line that turns its cache on,
    run in-process or in a subprocess, uses this directory too: no test reads or fills
    the user's ~/.cache/wmrjax, and a fresh clone starts cold, as a newcomer's does."""
    if "WMRJAX_CACHE_DIR" not in os.environ:
        if getattr(config, "cache", None) is None:  # -p no:cacheprovider: no cache
            return
        os.environ["WMRJAX_CACHE_DIR"] = str(config.cache.mkdir("jax-compile"))
    enable_compile_cache(os.environ["WMRJAX_CACHE_DIR"])
