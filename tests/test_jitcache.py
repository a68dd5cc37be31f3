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


def test_signature_of_is_numbas_typing_and_tells_apart_what_numba_does():
    """The remembered signatures equal ``numba.typeof``'s, also for arguments that numba
    types differently only by layout, writability, dtype, dimensions or a tuple's class."""
    from collections import namedtuple

    import numba
    import numpy as np

    from frictionstage.engine.jitcache import signature_of

    Pair = namedtuple("Pair", "a b")
    Other = namedtuple("Other", "a b")
    c = np.zeros((3, 4))
    readonly = np.zeros(4)
    readonly.flags.writeable = False
    variants = [
        (c, 1.0, 2, True),
        (np.asfortranarray(c), 1.0, 2, True),  # F layout
        (c[:, ::2], 1.0, 2, True),  # A layout
        (c.astype(np.float32), 1.0, 2, True),
        (np.zeros(12), 1.0, 2, True),
        (c, np.float64(1.0), np.int64(2), np.bool_(True)),
        (Pair(np.zeros(3), np.zeros(3, np.int64)), 1.0j, 2, False),
        (Other(np.zeros(3), np.zeros(3, np.int64)), 1.0j, 2, False),
        (Pair(readonly, np.zeros(3, np.int64)), 1.0j, 2, False),
        (Pair(np.zeros(3), (np.zeros(2), 3.0)), 1.0j, 2, False),
    ]
    seen = set()
    for args in variants:
        expected = tuple(numba.typeof(a) for a in args)
        assert signature_of(args) == expected
        assert signature_of(args) == expected  # remembered
        seen.add(expected)
    # numba types numpy's scalars as Python's: the sixth variant is the first one's
    # signature; every other variant has a signature of its own
    assert len(seen) == len(variants) - 1


def test_a_link_only_function_has_no_machine_code_of_its_own():
    """A function compiled for linking only (``jitcache.link_only``) runs inside its caller
    with the caller's result, while the JIT holds machine code for the caller and for an
    ordinary function compiled alike, not for it."""
    import types

    from numba import njit

    from frictionstage.engine.jitcache import link_only

    def helper(x):
        return 2.0 * x + 1.0

    def make(qualname):
        fn = types.FunctionType(helper.__code__, {}, qualname)
        fn.__qualname__ = qualname
        return njit(no_cpython_wrapper=True, no_cfunc_wrapper=True)(fn)

    assert link_only("helper__test_link_only")
    inner, plain = make("helper__test_link_only"), make("helper__test_ordinary")

    @njit
    def outer(x):
        return inner(x) * 3.0 + plain(x)

    assert outer(2.0) == 15.0 + 5.0
    engine = outer.overloads[outer.signatures[0]].library.codegen._engine

    def address(dispatcher):
        cres = dispatcher.overloads[dispatcher.signatures[0]]
        return engine.get_function_address(cres.fndesc.mangled_name)

    assert address(outer) != 0 and address(plain) != 0
    assert address(inner) == 0
