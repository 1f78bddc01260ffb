"""Test helper: write an unpickled NavSim cache back as a pickle under nuPlan's / NavSim's own global names.

It lets a test build a cache that NavSim could have written but the fixtures do not hold: one without the cached
values nuPlan derives (``CarFootprint.rear_axle``, ``OrientedBox.geometry``), one with a tampered cached value, or
an older layout without a field. The stand-ins of ``dreamerad_data.importers.unpickle`` are written as
NEWOBJ + BUILD of the class they stand in for, enum members as REDUCE(int) of their enum, so the result goes
through the same allow-list unpickler as a real cache.
"""

from __future__ import annotations

import copyreg
import io
import lzma
import pickle
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from dreamerad_data.importers import unpickle as up

#: The enum stand-ins by the short enum name an EnumMember carries.
_ENUMS = {e.qualified_name.rsplit(".", 1)[1]: e for e in (up.SceneFrameType, up.TrackedObjectType, up.SemanticMapLayer)}

#: state(obj) -> the state dict to write for a stand-in (return obj.__dict__ unchanged to keep it).
StateEdit = Callable[[up.PickledObject], Mapping[str, Any]]


class _NuplanPickler(pickle._Pickler):  # the pure-Python pickler: its dispatch table and save_global can be extended
    dispatch = dict(pickle._Pickler.dispatch)

    def __init__(self, handle: io.BytesIO, edit: StateEdit) -> None:
        super().__init__(handle, protocol=5)
        self._edit = edit

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, up.PickledObject):
            return copyreg.__newobj__, (type(obj),), dict(self._edit(obj))
        if isinstance(obj, up.EnumMember):
            return _ENUMS[obj.enum], (obj.value,)
        return NotImplemented

    def save_global(self, obj: Any, name: str | None = None) -> None:
        qualified = getattr(obj, "qualified_name", None)
        if isinstance(qualified, str) and qualified:
            module, short = qualified.rsplit(".", 1)
            self.save(module)
            self.save(short)
            self.write(pickle.STACK_GLOBAL)
            self.memoize(obj)
            return
        super().save_global(obj, name)

    def _save_enum(self, obj: up.EnumStandIn) -> None:
        self.save_global(obj)

    dispatch[up.EnumStandIn] = _save_enum


def dumps(obj: Any, edit: StateEdit = lambda o: o.__dict__) -> bytes:
    """Pickle an unpickled cache (stand-ins and all) under the original global names, states through ``edit``."""
    buffer = io.BytesIO()
    _NuplanPickler(buffer, edit).dump(obj)
    return buffer.getvalue()


def drop_fields(names: Mapping[str, set[str]]) -> StateEdit:
    """An edit that leaves out the given attributes per stand-in class short name (e.g. ``{"CarFootprint":
    {"rear_axle"}}``)."""

    def edit(obj: up.PickledObject) -> Mapping[str, Any]:
        dropped = names.get(type(obj).__name__, set())
        return {k: v for k, v in obj.__dict__.items() if k not in dropped}

    return edit


def rewrite_cache(path: Path, edit: StateEdit) -> None:
    """Load a ``metric_cache.pkl`` through the allow-list, apply ``edit`` to every stand-in's state and write it
    back as xz, as NavSim does."""
    cache = up.safe_loads(lzma.decompress(path.read_bytes()))
    path.write_bytes(lzma.compress(dumps(cache, edit), preset=0))
