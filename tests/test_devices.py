"""The batch entry points split a batch over several host devices and give the same numbers."""

import dataclasses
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
traj = w.simulate_batch(w.Gains.paper(), batch, t_final=0.05)
from wmrjax._infra import devices
eleven = w.sample_scenarios(jax.random.PRNGKey(5), 11)
def eleven_loss(g, b):
    return w.tracking_cost_batch(g, b, t_final=0.5).loss.mean()
# 1 device: the reference, in one pass; 3 devices: each device's share of 4 in 2 chunks
# of 2 (1 padding), under a shard_map (chunks on one device: the in-process tests below)
devices.CPU_CHUNK = 2 if {devices} > 1 else 10**9
if {devices} > 1:
    assert "shard_map" in str(jax.make_jaxpr(eleven_loss)(w.Gains.paper(), eleven))
grad_eleven = jax.jit(jax.grad(eleven_loss))(w.Gains.paper(), eleven)
devices.CPU_CHUNK = 10**9  # the search below in one pass per device
import optax
from wmrjax.search.scenario_space import paper_box
from wmrjax.search.worst_case import Attack, ascent_step, gradient_search
adam = optax.adam(0.2)  # 3 steps from 3 restarts: the later steps take the first's outputs
attack = Attack("ise", w.Robust(), w.Gains.paper(), w.Settings(t_final=0.5))
ascent = ascent_step(attack, paper_box(), adam)
search = gradient_search(ascent, adam, paper_box(), jax.random.PRNGKey(6), 9, 3, cost_ratio=1.0)
print(json.dumps({{
    "devices": len(jax.devices()),
    "loss": costs.loss.tolist(),
    "grad_eleven": [float(x) for leaf in grad_eleven for x in jax.numpy.ravel(leaf)],
    "pose": traj.pose[:, -1].tolist(),
    "ascent": search.values.tolist(),
    "ascent_compiles": ascent._cache_size(),
}}))
"""


def _run(devices: int) -> dict:
    out = run_python("-c", _SCRIPT.format(devices=devices), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_sharded_batch_equals_unsharded():
    one, three = _run(1), _run(3)
    assert one["devices"] == 1 and three["devices"] == 3
    for field in ("loss", "pose", "ascent"):
        np.testing.assert_allclose(three[field], one[field], rtol=1e-12, atol=1e-12)
    assert one["ascent_compiles"] == three["ascent_compiles"] == 1  # its outputs replicated
    # in chunks over 3 devices (a shard_map), against one pass on one
    np.testing.assert_allclose(three["grad_eleven"], one["grad_eleven"], rtol=1e-12, atol=1e-12)


def test_configure_cpu_refuses_after_backend_start():
    import jax

    from wmrjax._infra.devices import configure_cpu

    jax.devices()
    with pytest.raises(RuntimeError, match="before JAX creates its backends"):
        configure_cpu()


def _chunked_and_whole(monkeypatch, make, arg):
    """(in chunks of two entries per device, in one pass): make() builds the function anew
    for each, so that no jit cache carries one's trace to the other."""
    from wmrjax._infra import devices

    whole_pass = make()(arg)
    with monkeypatch.context() as patch:
        patch.setattr(devices, "CPU_CHUNK", 2)
        return make()(arg), whole_pass


def test_a_batch_in_chunks_gives_what_one_pass_gives(monkeypatch):
    import jax
    import jax.numpy as jnp

    from wmrjax._infra.devices import over_devices

    # 7 entries, each its own numbers: a chunk out of order or out of place shows
    batch = {"x": jnp.linspace(0.0, 1.0, 21).reshape(7, 3), "y": jnp.arange(7.0)}
    calls = []

    def fn(b):  # each entry its own: a sum over its own row only
        calls.append(jax.tree.leaves(b)[0].shape[0])
        return jax.vmap(lambda e: jnp.sin(e["x"]).sum() * e["y"] + e["y"] ** 2)(b)

    def loss(scale):
        return jnp.sum(over_devices(fn, jax.tree.map(lambda v: scale * v, batch)) ** 2)

    n_devices = len(jax.devices())
    chunk = 2 * n_devices
    eager = _chunked_and_whole(monkeypatch, lambda: lambda b: over_devices(fn, b), batch)
    if n_devices < 4:  # 7 entries are more than 2 per device: chunks of 2 per device
        assert calls[1:] == [chunk] * -(-7 // chunk)
    jitted = _chunked_and_whole(monkeypatch, lambda: jax.jit(lambda b: over_devices(fn, b)), batch)
    for chunked, whole_pass in (eager, jitted):
        assert chunked.shape == (7,)
        np.testing.assert_array_equal(chunked, whole_pass)
    grads = _chunked_and_whole(monkeypatch, lambda: jax.jit(jax.grad(loss)), 1.5)
    np.testing.assert_allclose(*grads, rtol=1e-14)
    assert np.isfinite(grads[0]) and grads[0] != 0


def test_the_baseline_runs_in_chunks_with_its_gains_on_every_device(monkeypatch):
    """FL rolled out in chunks under jit, its gains replicated over the devices as the
    tuner places them: that placement does not hold inside the chunks' shard_map, where
    the gains enter as its input (closed over, FL's zeros_like of a gain carried the
    placement there: a ValueError)."""
    import jax

    import wmrjax as w
    from wmrjax._infra.devices import replicate

    batch = w.sample_scenarios(jax.random.PRNGKey(1), 5)
    gains = replicate(w.Gains.paper())

    def make():
        fl = w.FeedbackLinearization()
        return jax.jit(lambda g: w.rollout_batch(fl, g, batch, t_final=0.05).costs.loss)

    chunked, whole_pass = _chunked_and_whole(monkeypatch, make, gains)
    np.testing.assert_array_equal(chunked, whole_pass)
    assert np.all(np.isfinite(chunked))


def test_a_controller_that_copies_and_multiplies_its_parameters_has_a_reverse_gradient(
    monkeypatch,
):
    """A user's controller whose law copies a parameter (zeros_like) and multiplies
    parameters, its parameters replicated over the devices as the tuner places them, in
    reverse mode under jit, in chunks (a shard_map): the parameters enter each device's
    share as inputs of the shard_map, so their placement holds there (closed over, it did
    not: a ValueError)."""
    import jax
    import jax.numpy as jnp

    import wmrjax as w
    from wmrjax._infra import devices
    from wmrjax._infra.devices import replicate

    monkeypatch.setattr(devices, "CPU_CHUNK", 2)

    @dataclasses.dataclass(frozen=True)
    class Damped(w.Controller):
        def space(self):
            return w.ParamSpace({"kd": jnp.array([[5.0], [4.0]])}, {"kd": w.Positive(0.1, 50.0)})

        def __call__(self, target, pose, wheel_speed, state, params, model):
            gain = jnp.ones(2) @ params["kd"] + jnp.zeros_like(params["kd"][0, 0])
            torque = -gain * wheel_speed
            return w.ControlOutput(torque, (), target.pos - pose[:2], wheel_speed)

    batch = w.sample_scenarios(jax.random.PRNGKey(2), 4)
    params = replicate(Damped().default_params())

    def loss(p):
        return w.rollout_batch(Damped(), p, batch, t_final=0.05).costs.loss.mean()

    grad = jax.jit(jax.grad(loss))(params)["kd"]
    monkeypatch.setattr(devices, "CPU_CHUNK", 10**9)
    single = jax.grad(loss)(Damped().default_params())["kd"]  # one pass, no shard_map
    np.testing.assert_allclose(grad, single, rtol=1e-12)
    assert np.all(np.isfinite(grad)) and np.all(grad != 0)


@pytest.mark.slow
def test_rollouts_in_chunks_give_what_one_pass_gives(monkeypatch):
    import jax

    import wmrjax as w
    from wmrjax._infra import devices

    batch = w.sample_scenarios(jax.random.PRNGKey(4), 5)  # 5: the last chunk padded

    def losses(b):
        return w.tracking_cost_batch(w.Gains.paper(), b, t_final=0.3).loss

    def mean_loss(g):  # the batch closed over: concrete, inside a traced function
        return w.tracking_cost_batch(g, batch, t_final=0.3).loss.mean()

    np.testing.assert_array_equal(*_chunked_and_whole(monkeypatch, lambda: losses, batch))
    with monkeypatch.context() as patch:  # one loop in the program, not a copy per chunk
        patch.setattr(devices, "CPU_CHUNK", 2)
        program = str(jax.make_jaxpr(mean_loss)(w.Gains.paper()))
        assert program.count("shard_map") == 1
    (chunked_loss, chunked_grad), (loss, grad) = _chunked_and_whole(
        monkeypatch, lambda: jax.jit(jax.value_and_grad(mean_loss)), w.Gains.paper()
    )
    np.testing.assert_allclose(chunked_loss, loss, rtol=1e-13)
    for a, b in zip(jax.tree.leaves(chunked_grad), jax.tree.leaves(grad), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
