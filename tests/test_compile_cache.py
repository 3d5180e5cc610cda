"""The persistent compilation cache: a second process reuses what the first compiled."""

import pytest
from helpers import run_python

SCRIPT = """
import logging
import sys
import jax
logging.basicConfig(level=logging.WARNING)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_log_compiles", True)  # cache hits and misses as warnings
from wmrjax._infra.compile_cache import enable_compile_cache
enable_compile_cache(sys.argv[1])
import wmrjax as w
print(float(w.tracking_cost(w.Gains.paper(), w.paper_scenario(), t_final=0.3).loss))
"""


@pytest.mark.slow
def test_second_process_reuses_the_cache(tmp_path):
    def run():
        proc = run_python("-c", SCRIPT, str(tmp_path), timeout=300, check=True)
        hits = "Persistent compilation cache hit for 'jit__rollout'" in proc.stderr
        return proc.stdout.strip(), hits

    loss, hit = run()
    assert not hit and any(p.name.startswith("jit__rollout") for p in tmp_path.iterdir())
    again, hit = run()
    assert hit and again == loss
