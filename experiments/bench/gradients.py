"""The gradients of the batch-mean loss w.r.t. the gains, in reverse and forward mode,
against the forward pass; and the float32 loss and gradient against the float64 ones."""

import os

import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w
from experiments.bench.timing import REPEATS, SIZES, cast, timed


def gradients(size: str) -> dict:
    """Forward- and reverse-mode gradients of the batch-mean loss, against the forward pass."""
    jax.config.update("jax_enable_x64", True)
    t_final, batch = SIZES[size]["t_final"], SIZES[size]["grad_batch"]
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), batch)
    space = w.gain_space()
    theta = space.to_vector(w.Gains.paper())

    def mean_loss(v, s):
        return jnp.mean(w.tracking_cost_batch(space.to_params(v), s, t_final=t_final).loss)

    # the forward pass, the ratios' denominator, at its best of REPEATS: a single run of
    # the quick size's short rollout is mostly its first dispatch
    f_compile, f_run, loss64 = timed(mean_loss, theta, scenarios, repeats=REPEATS)
    j_compile, j_run, grad_fwd = timed(jax.jacfwd(mean_loss), theta, scenarios)
    out = {
        "batch": batch,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "forward_s": f_run,
        "forward_compile_s": f_compile,
        "forward_mode_s": j_run,
        "forward_mode_ratio": j_run / f_run,
        "forward_mode_compile_s": j_compile,
    }
    compiled = []
    r_compile, r_run, grad_rev = timed(jax.grad(mean_loss), theta, scenarios, compiled_out=compiled)
    memory = compiled[0].memory_analysis()
    theta32, s32 = cast(theta, "float32"), cast(scenarios, "float32")
    loss32, grad32 = jax.jit(jax.value_and_grad(mean_loss))(theta32, s32)
    loss64, loss32, grad32 = float(loss64), float(loss32), np.asarray(grad32, float)
    out |= {
        "reverse_s": r_run,
        "reverse_ratio": r_run / f_run,
        "reverse_compile_s": r_compile,
        "reverse_peak_bytes_xla": int(
            memory.temp_size_in_bytes + memory.argument_size_in_bytes + memory.output_size_in_bytes
        ),
        "reverse_vs_forward_mode_max_rel": float(
            np.max(np.abs(np.asarray(grad_rev) - grad_fwd) / np.abs(grad_fwd))
        ),
        "float32_loss_rel_diff": abs(loss32 - loss64) / abs(loss64),
        "float32_grad_rel_diff": float(
            np.max(np.abs(grad32 - np.asarray(grad_rev)) / np.abs(np.asarray(grad_rev)))
        ),
    }
    return out


MODE_RULE_BATCHES = (8, 64)  # the tuner's training batch, and a large one
MODE_RULE_SIZES = (2, 4, 6, 8, 16)  # parameters


def mode_rule(size: str) -> dict:
    """Forward mode against reverse mode by parameter count, where `--grad-mode auto`'s rule
    (`tuning.gradient.FORWARD_MODE_MAX_PARAMS`) comes from.

    n parameters, replicated over the devices as the tuner places them, mapped to the 8
    gains by a fixed 8 × n matrix; the batch-mean loss at the run's horizon, differentiated
    by the tuner's own `ForwardMode` and `ReverseMode`. Each row has both modes' compile
    and run seconds (best of REPEATS) and their tuning time, compile + the default
    iterations × run: what a cold default run waits for, the rule's criterion. Full run
    only: the quick run's short rollouts would time dispatch."""
    from tuning.config import OptimizerConfig
    from tuning.gradient import (
        FORWARD_MODE_MAX_PARAMS,
        AutoMode,
        ForwardMode,
        ReverseMode,
        loss_and_grad,
    )
    from wmrjax._infra.devices import replicate

    if size != "full":
        return {"skipped": "measured in the full run only"}
    t_final, steps = SIZES[size]["t_final"], OptimizerConfig().iterations
    space = w.gain_space()
    base = space.to_vector(w.Gains.paper())
    rows = []
    for batch in MODE_RULE_BATCHES:
        scenarios = w.sample_scenarios(jax.random.PRNGKey(0), batch)
        for n in MODE_RULE_SIZES:
            mixing = jnp.asarray(np.random.default_rng(n).normal(size=(8, n)) * 0.01)

            def mean_loss(v, s, mixing=mixing):
                params = space.to_params(base + mixing @ v)
                value = jnp.mean(w.tracking_cost_batch(params, s, t_final=t_final).loss)
                return value, value

            theta = replicate(jnp.zeros(n))
            row = {"batch": batch, "n": n}
            for name, mode in (("fwd", ForwardMode()), ("rev", ReverseMode())):
                compile_s, run_s, _ = timed(
                    loss_and_grad(None, mode, mean_loss), theta, scenarios, repeats=REPEATS
                )
                row |= {
                    f"{name}_compile_s": compile_s,
                    f"{name}_s": run_s,
                    f"{name}_tuning_s": compile_s + steps * run_s,
                }
            row["faster"] = "fwd" if row["fwd_tuning_s"] < row["rev_tuning_s"] else "rev"
            row["rule"] = AutoMode().for_size(n).shorthand()
            rows.append(row)
            print(f"gradient mode rule: {row}")
    return {"forward_mode_max_params": FORWARD_MODE_MAX_PARAMS, "iterations": steps, "rows": rows}
