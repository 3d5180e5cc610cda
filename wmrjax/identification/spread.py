"""The spread of an identified scenario: read from its identified.json, and scenarios drawn
around it."""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax.identification.verdict import failure_causes
from wmrjax.io.scenario_file import load_scenario
from wmrjax.model.scenario import Scenario
from wmrjax.params.space import DOMAINS, load_json, path_name


def load_identified(path, accept_failed: bool = False) -> tuple[Scenario, dict]:
    """(scenario, spread) of an identified.json; a plain scenario file (`save_scenario`)
    gives an empty spread. A file whose verdict is failed raises ValueError naming its
    causes, unless accept_failed."""
    data = load_json(path, lambda d: d)
    data = data if isinstance(data, dict) else {}
    causes = failure_causes(data)
    if causes and not accept_failed:
        raise ValueError(
            f"{path} is a failed identification ({'; '.join(causes)}): identify again "
            "(tuning.identify's WARNING says what to try), or --accept-failed-identification "
            "to use it anyway"
        )
    return load_scenario(path), data.get("spread", {})


def draws_around(scenario: Scenario, spread: dict, key: Array, n: int, widen: float = 1.0):
    """n scenarios (a batch) around `scenario`: each leaf of `spread` drawn with standard
    deviation widen × its standard error (its domain's `perturbed`: log-normal for a
    `Positive` leaf, so that it stays positive; an entry without one is kept), every
    other leaf as in `scenario`. A kind not in `wmrjax.params.space.DOMAINS` raises ValueError."""
    if n < 1 or not widen >= 0:
        raise ValueError(f"need n >= 1 and widen >= 0, got n={n}, widen={widen}")
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), scenario)
    flat, treedef = jax.tree_util.tree_flatten_with_path(batch)
    keys = dict(zip(sorted(spread), jax.random.split(key, max(len(spread), 1)), strict=False))
    leaves = []
    for path, leaf in flat:
        name = path_name(path)
        if name not in spread:
            leaves.append(leaf)
            continue
        stderr = np.array(spread[name]["stderr"], dtype=float)  # None (not identifiable): NaN
        stderr = np.nan_to_num(stderr, nan=0.0).reshape(np.shape(leaf)[1:]) * widen
        stderr = jnp.broadcast_to(stderr, leaf.shape)
        noise = jax.random.normal(keys[name], jnp.shape(leaf), leaf.dtype)
        leaves.append(_domain_of(name, spread[name]).perturbed(leaf, stderr, noise))
    return treedef.unflatten(leaves)


def _domain_of(name: str, entry: dict):
    """The domain (`wmrjax.params.space.DOMAINS`) of a spread entry, by the kind it names."""
    kind = entry.get("kind")
    if not isinstance(kind, str) or kind not in DOMAINS:
        raise ValueError(f"spread.{name}.kind must be one of {sorted(DOMAINS)}, got {kind!r}")
    return DOMAINS[kind]
