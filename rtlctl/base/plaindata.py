"""`quick_init`: a frozen dataclass built at telemetry rates without paying for its freezing.

A frozen dataclass's generated `__init__` sets each field with `object.__setattr__` (the class
forbids plain assignment): about 0.4 µs a field, 8 µs for a 19-field Snapshot — more than
everything else the adapter does per sample. Snapshots and monitor states are built ten times a
second per vehicle, so this writes the fields straight into the new instance's `__dict__`
instead: the same object (frozen, compared and hashed as before), built about five times faster.
Only for frozen dataclasses without defaults, `__post_init__` or slots, which is checked.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def quick_init(cls: type[T]) -> type[T]:
    """Give the frozen dataclass `cls` an `__init__` that fills `__dict__` directly."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or hasattr(cls, "__slots__"):
        raise TypeError(f"{cls.__name__}: quick_init is for frozen dataclasses without slots")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: quick_init would skip __post_init__")
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if any(
        not f.init
        or f.default is not dataclasses.MISSING
        or f.default_factory is not dataclasses.MISSING
        for f in fields
    ):
        raise TypeError(f"{cls.__name__}: quick_init needs every field given to __init__")
    names = [f.name for f in fields]
    body = "".join(f"    d[{n!r}] = {n}\n" for n in names) or "    pass\n"
    source = f"def __init__(self, {', '.join(names)}):\n    d = self.__dict__\n{body}"
    namespace: dict[str, Any] = {}
    exec(source, {}, namespace)  # generated from the field names only
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    setattr(cls, "__init__", init)  # noqa: B010 - a generated method, as dataclasses does
    return cls
