"""The batch entry points split a batch over several host devices and give the same numbers."""

import json

import numpy as np
import pytest
from helpers import run_python

_SCRIPT = """
import json, jax
from wmrjax._infra.devices import configure_cpu
configure_cpu(host_devices={devices}, whole_loops=False)  # whole loops compile slowly
jax.config.update("jax_enable_x64", True)
import wmrjax as w
batch = w.sample_scenarios(jax.random.PRNGKey(4), 5)  # 5: padded to a multiple of the devices
costs = w.tracking_cost_batch(w.Gains.paper(), batch, t_final=0.5)
grad = jax.grad(lambda g: w.tracking_cost_batch(g, batch, t_final=0.5).loss.mean())(w.Gains.paper())
traj = w.simulate_batch(w.Gains.paper(), batch, t_final=0.05)
print(json.dumps({{
    "devices": len(jax.devices()),
    "loss": costs.loss.tolist(),
    "grad": [float(x) for leaf in grad for x in jax.numpy.ravel(leaf)],
    "pose": traj.pose[:, -1].tolist(),
}}))
"""


def _run(devices: int) -> dict:
    out = run_python("-c", _SCRIPT.format(devices=devices), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_sharded_batch_equals_unsharded():
    one, three = _run(1), _run(3)
    assert one["devices"] == 1 and three["devices"] == 3
    for field in ("loss", "grad", "pose"):
        np.testing.assert_allclose(three[field], one[field], rtol=1e-12, atol=1e-12)


def test_configure_cpu_refuses_after_backend_start():
    import jax

    from wmrjax._infra.devices import configure_cpu

    jax.devices()
    with pytest.raises(RuntimeError, match="before JAX creates its backends"):
        configure_cpu()
