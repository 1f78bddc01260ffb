"""Python's cyclic garbage collector paused around allocation-heavy batches."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def gc_paused() -> Iterator[None]:
    """Disable the cyclic collector inside the block; its previous state comes back on exit, also on an error.

    A PDM-Closed batch keeps tens of thousands of shapely geometries alive until it ends. They form no reference
    cycles, yet the collector re-scans them: on the dev scenes a full collection ran in most passes over 80
    scenes and cost about 0.8 ms per scene. Reference counting frees everything as before; cycles made inside
    the block are collected by the first collection after it. The switch is process-wide, so other threads'
    cycles also wait until the block ends.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
