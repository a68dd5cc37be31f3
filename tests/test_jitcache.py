"""The collector's thresholds while the engine compiles (``engine.jitcache.relaxed_collector``)."""

import gc
import threading

import pytest

from frictionstage.engine.jitcache import COMPILE_GC_THRESHOLDS, relaxed_collector


@pytest.fixture
def thresholds():
    saved = gc.get_threshold()
    yield saved
    gc.set_threshold(*saved)


def test_raised_inside_and_restored_after(thresholds):
    gc.set_threshold(700, 10, 10)
    with relaxed_collector():
        assert gc.get_threshold() == COMPILE_GC_THRESHOLDS
    assert gc.get_threshold() == (700, 10, 10)


def test_never_lowers_a_threshold(thresholds):
    gc.set_threshold(10**6, 5, 10**4)
    with relaxed_collector():
        inside = gc.get_threshold()
    assert inside == (10**6, COMPILE_GC_THRESHOLDS[1], 10**4)
    assert gc.get_threshold() == (10**6, 5, 10**4)


def test_restored_on_an_exception(thresholds):
    gc.set_threshold(700, 10, 10)
    with pytest.raises(RuntimeError), relaxed_collector():
        raise RuntimeError("inside")
    assert gc.get_threshold() == (700, 10, 10)


def test_blocks_of_several_threads_restore_when_the_last_ends(thresholds):
    """Two threads' blocks overlap, the first to open closes first: the thresholds stay
    raised until the second closes, then come back to the ones before both."""
    gc.set_threshold(700, 10, 10)
    opened, release_second = threading.Event(), threading.Event()
    seen = {}

    def second():
        with relaxed_collector():
            opened.set()
            release_second.wait(10)
            seen["while the second is open"] = gc.get_threshold()

    with relaxed_collector():
        worker = threading.Thread(target=second)
        worker.start()
        assert opened.wait(10)
    seen["after the first closed"] = gc.get_threshold()
    release_second.set()
    worker.join(10)
    assert seen["after the first closed"] == COMPILE_GC_THRESHOLDS
    assert seen["while the second is open"] == COMPILE_GC_THRESHOLDS
    assert gc.get_threshold() == (700, 10, 10)
