"""freeze_startup_heap: the objects alive at the call leave the collector's generations."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import pytest

from taskctl.runtime.heap import freeze_startup_heap


@pytest.fixture
def unfrozen() -> Iterator[None]:
    """Give the frozen objects back to the collector after the test."""
    yield
    gc.unfreeze()


def _tracked(obj: object) -> bool:
    return any(o is obj for o in gc.get_objects())


@pytest.mark.usefixtures("unfrozen")
def test_objects_alive_at_the_freeze_are_no_longer_traversed() -> None:
    before = [[i] for i in range(100)]  # containers: tracked by the collector
    assert _tracked(before)
    count = freeze_startup_heap()
    assert count == gc.get_freeze_count() >= len(before)
    assert not _tracked(before)
    after: list[list[int]] = [[1]]
    assert _tracked(after)  # created after the freeze: collected as usual


@pytest.mark.usefixtures("unfrozen")
def test_cyclic_garbage_is_collected_before_the_freeze() -> None:
    class Node:
        partner: object = None

    a, b = Node(), Node()
    a.partner, b.partner = b, a
    alive = weakref.ref(a)
    del a, b
    gc.disable()  # only the freeze's own collection may find the cycle
    try:
        assert alive() is not None
        freeze_startup_heap()
        assert alive() is None
    finally:
        gc.enable()
