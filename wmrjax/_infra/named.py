"""Behaviour classes that carry their own short names: what a string shorthand turns into.

A base of behaviours declares the option it fills, `class Layers(Named, option="layers")`;
each concrete class may declare its name, `class SmoothLayers(Layers, name="smooth")`.
The base then knows its named classes: `Layers.of("smooth")` is `SmoothLayers()`,
`Layers.of(obj)` returns a `Layers` instance as it is, and `Layers.named()` lists the
names, which `wmrjax.registry` turns into the command line's tables. A class without a
name works wherever an instance is passed; it only has no shorthand. A named class
must be constructible without arguments.
"""

import abc
from typing import ClassVar


class Named(abc.ABC):
    """Base of the behaviour bases (boundary layers, adaptation laws, ...); see the module
    docstring.

    Attributes:
        option: the keyword the behaviour is given as ("layers"), in error messages.
    """

    option: ClassVar[str]
    _classes: ClassVar[dict[str, type]]  # name -> class, of the base
    _declared_name: ClassVar[str | None] = None  # not `name`: a dataclass field may be

    def __init_subclass__(cls, option: str | None = None, name: str | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if option is not None:  # a new base: its own table of names
            cls.option, cls._classes = option, {}
        cls._declared_name = name  # not inherited: a subclass of a named class is another one
        if name is None:
            return
        known = cls._classes.get(name)
        if known is not None and _where(known) != _where(cls):  # a re-run module may redefine
            raise ValueError(f"{cls.option} {name!r} is taken by {_where(known)}")
        cls._classes[name] = cls

    @classmethod
    def named(cls) -> dict[str, type]:
        """name -> class, for every named class of this base, in the order declared."""
        return dict(cls._classes)

    @classmethod
    def of(cls, value):
        """value if it is an instance of this base, else an instance of the class it names."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str) and value in cls._classes:
            return cls._classes[value]()
        raise ValueError(
            f"{cls.option} must be one of {sorted(cls._classes)} or a "
            f"{cls.__module__}.{cls.__name__} instance, got {value!r}"
        )

    def shorthand(self) -> str | None:
        """The name that `of` turns into a value equal to this one; None if there is none."""
        cls, name = type(self), type(self)._declared_name
        if name is None or cls._classes.get(name) is not cls:
            return None
        return name if cls() == self else None


def _where(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
