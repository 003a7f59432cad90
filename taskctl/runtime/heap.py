"""The daemons' startup heap: collected once, then frozen out of the garbage collector."""

from __future__ import annotations

import gc


def freeze_startup_heap() -> int:
    """Collect, then move every object alive now into the collector's permanent generation.

    Called by serve, robot and `run` just before their control loop. A full collection of a
    serve process's startup heap (about 95 000 objects: Pinocchio, Zenoh, Rerun, NumPy) takes
    about 60 ms on the project's test machine (measured 2026-12-24), with the GIL held; Python
    runs one whenever the objects surviving younger collections grow by a quarter of the
    heap, so a long-running 1 kHz loop would stall for some 60 ticks now and then. Frozen,
    those objects are never traversed again: a full collection walks only what the loop
    created since (2 µs right after the freeze). Frozen objects are still freed by reference
    counting; only a reference cycle among them would never be collected. Returns the number
    of objects frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
