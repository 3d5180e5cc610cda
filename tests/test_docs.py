"""help() shows every field of every public pytree, with its shape or unit."""

import pydoc
import typing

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
