"""help() shows every field of every public pytree, with its shape or unit; inner_gain's
sign is stated once."""

import pydoc
import typing
from pathlib import Path

import pytest

import wmrjax as w

PYTREES = [
    getattr(w, name)
    for name in w.__all__
    if isinstance(getattr(w, name), type) and issubclass(getattr(w, name), tuple)
]


@pytest.mark.parametrize("cls", PYTREES, ids=lambda c: c.__name__)
def test_help_documents_every_field(cls):
    text = pydoc.render_doc(cls, renderer=pydoc.plaintext)
    documented = [line.strip() for line in (cls.__doc__ or "").splitlines()]
    for field in cls._fields:
        lines = [line for line in documented if line.startswith(f"{field}:")]
        assert lines, f"{cls.__name__}.{field} is not documented"
        assert len(lines[0]) > len(field) + 3, f"{cls.__name__}.{field} has an empty entry"
        assert f"{field}:" in text


def test_every_public_pytree_is_covered():
    assert {c.__name__ for c in PYTREES} >= {"Scenario", "Trajectory", "Costs", "Gains", "Target"}
    assert all(typing.get_type_hints(c) for c in PYTREES)


def test_inner_gains_sign_is_stated_once_and_referred_to():
    """G with τ ≈ τ₀ - G s, positive for damping; nowhere in the protocol's docs ∂τ/∂s."""
    doc = w.Controller.inner_gain.__doc__
    assert "τ ≈ τ₀ − G s" in doc and "G = −∂τ/∂s" in doc and "positive" in doc
    root = Path(__file__).parents[1]
    for name in (
        "docs/extending.md",
        "docs/examples/pid_feedforward.py",
        "wmrjax/sim/stiffness.py",
        "wmrjax/control/robust.py",
        "wmrjax/control/feedback_linearization.py",
    ):
        text = (root / name).read_text()
        assert "∂τ/∂s" not in text and "Controller.inner_gain" in text, name
