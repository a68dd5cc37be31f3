"""CSV text of float arrays: byte for byte what ``"%.15g" % value`` writes, compiled.

Every CSV the commands write (``trajectory.csv`` of ``simulate``, ``move`` and ``track``)
gives each number as ``%.15g``: fifteen significant digits, correctly rounded.  CPython
formats one such number in about 0.7 us, so a run that writes one sample a drive cycle
spends as long formatting its CSV as a quarter of its integration.  :func:`format_rows`
writes the same text from compiled code in about a tenth of that (70-150 ns a number).

How a number is formatted: for a finite non-zero ``x`` with decimal exponent ``k``
(``10**k <= |x| < 10**(k+1)``), the fifteen digits are ``|x| * 10**(14 - k)`` rounded to
the nearest integer (ties to even).  That product is formed in double-double arithmetic
(an exact product by ``fma`` and a power of ten held as the sum of two doubles, exact up to
``10**22``), which is within 1e-16 of the exact one.  A product whose fractional part lies
within 1e-9 of one half is decided exactly where the power of ten is exact (a product with
``10**0`` to ``10**22``, or a division by ``10**1`` to ``10**22`` for numbers from 1e15: the
sign of an ``fma`` residual); elsewhere such a block, and any block holding an infinity or
a NaN, is formatted by CPython instead.  The digits are then written as C's
``%g`` writes them: positional for ``-4 <= k < 15``, else with a two-digit-or-more
exponent, trailing zeros removed.

The compiled function is cached on disk like the engine (:mod:`frictionstage.engine.jitcache`).
A run that writes at least :data:`COMPILED_FROM` numbers uses the compiled formatter
(:func:`use_compiled`): loaded in about 10 ms, or compiled on its first use (about 1.5 s of
CPU, once, said on standard error; ``frictionstage warmup`` compiles it too); a smaller one
is formatted by CPython, where loading the compiled code would cost more than it saves.
"""

from __future__ import annotations

import math
import sys
import threading

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["COMPILED_FROM", "format_rows", "format_rows_python", "use_compiled"]

#: Numbers from which a run uses the compiled formatter (CPython formats this many in about
#: 35 ms; the cached code loads in about 10 ms).
COMPILED_FROM = 50_000

#: The significant digits written (``%.15g``).
DIGITS = 15
#: The smallest and largest power of ten the formatter scales by: ``14 - k`` for the
#: decimal exponents ``k`` of doubles (subnormals from -324, the largest 308), one more on
#: each side for the exponent's first estimate.
_S_MIN, _S_MAX = 14 - 309, 14 + 325
#: Powers beyond ``_S_SPLIT`` in size are paired with a scaling by two to the ``_E2`` so
#: that neither factor leaves the normal range of doubles.
_S_SPLIT, _E2 = 280, 200
#: The largest power of ten a double holds exactly.
_EXACT = 22
#: Bytes a number can take: a sign, 15 digits, a point, "e-308" (positional numbers are at
#: most "-0.000" and 15 digits), and its separator.
_MAX_BYTES = 24


def _powers() -> tuple[np.ndarray, np.ndarray]:
    """``10**s`` (times ``2**-_E2`` above ``_S_SPLIT``, ``2**_E2`` below ``-_S_SPLIT``) as
    the sum of two doubles, each correctly rounded, for ``s`` from ``_S_MIN`` to ``_S_MAX``
    (Python's division of integers rounds correctly)."""
    n = _S_MAX - _S_MIN + 1
    hi, lo = np.empty(n), np.empty(n)
    for i in range(n):
        s = _S_MIN + i
        num, den = (10**s, 1) if s >= 0 else (1, 10**-s)
        if s > _S_SPLIT:
            den <<= _E2
        elif s < -_S_SPLIT:
            num <<= _E2
        h = num / den
        h_num, h_den = h.as_integer_ratio()
        hi[i], lo[i] = h, (num * h_den - h_num * den) / (den * h_den)
    return hi, lo


_tables: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
_compiled = None
_LOCK = threading.Lock()


def _kernel():
    """The compiled formatter, loaded from numba's disk cache or compiled (once: about 1.5 s
    of CPU, said on standard error) by its first call here."""
    global _compiled, _tables
    if _compiled is None:
        from frictionstage.engine.jitcache import cached_njit, relaxed_collector

        with _LOCK:
            if _compiled is None:
                kernel = cached_njit(nogil=True, error_model="numpy", _nrt=False)(_format_block)
                pairs = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8)
                tables = (*_powers(), pairs)
                scratch = (np.empty(DIGITS, np.uint8), np.empty(64, np.uint8))
                listener = _CompileNotice(kernel)
                with (
                    numba.core.event.install_listener("numba:compile", listener),
                    relaxed_collector(),
                ):
                    kernel(np.zeros((1, 1)), *tables, *scratch)
                _tables, _compiled = tables, kernel
    return _compiled


def use_compiled(numbers: int) -> bool:
    """Whether a run (or a block) of ``numbers`` numbers is formatted by the compiled
    formatter: from :data:`COMPILED_FROM`."""
    return numbers >= COMPILED_FROM


class _CompileNotice(numba.core.event.Listener):
    """Says on standard error that the formatter is being compiled, and where to."""

    def __init__(self, dispatcher) -> None:
        self.dispatcher = dispatcher

    def on_start(self, event) -> None:
        if (event.data or {}).get("dispatcher") is self.dispatcher:
            folder = getattr(getattr(self.dispatcher, "_cache", None), "cache_path", None)
            print(
                "frictionstage: note: compiling the CSV number formatter; this happens "
                f"once and takes a few seconds of CPU; the result is cached in {folder}",
                file=sys.stderr,
                flush=True,
            )

    def on_end(self, event) -> None:
        pass


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``fma``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(double, [double] * 3), "llvm.fma.f64"
        )
        return builder.call(fn, args)

    return sig, codegen


def _format_block(block, hi, lo, pairs, digits, out):  # pragma: no cover - compiled
    """Write the rows of ``block`` (2-D float64) into ``out`` (uint8) as ``%.15g`` CSV
    lines, with ``digits`` (uint8, 15) as scratch; return the bytes written, or -1 where a
    number needs CPython (see the module)."""
    scale_up = 2.0**_E2
    scale_down = 2.0**-_E2
    hundred = np.uint64(100)
    pos = 0
    n_rows, n_cols = block.shape
    for i in range(n_rows):
        for j in range(n_cols):
            x = block[i, j]
            if j > 0:
                out[pos] = 44  # ","
                pos += 1
            if x != x or x - x != 0.0:  # NaN or infinity
                return -1
            if x == 0.0:
                if math.copysign(1.0, x) < 0.0:
                    out[pos] = 45  # "-"
                    pos += 1
                out[pos] = 48
                pos += 1
                continue
            a = abs(x)
            k = int(math.floor(math.log10(a)))
            d = np.uint64(0)
            for _ in range(4):
                s = DIGITS - 1 - k
                if s < _S_MIN or s > _S_MAX:
                    return -1
                b = a * scale_up if s > _S_SPLIT else (a * scale_down if s < -_S_SPLIT else a)
                pl = lo[s - _S_MIN]
                divide = -_EXACT <= s < 0  # by an exact power of ten, 10**-s
                if divide:
                    p = hi[-s - _S_MIN]
                    vh = b / p
                    rest = _fma(-vh, p, b)  # b == vh * p + rest exactly
                    small = rest / p
                else:
                    p = hi[s - _S_MIN]
                    vh = b * p
                    rest = _fma(b, p, -vh)  # b * p == vh + rest exactly
                    small = rest + b * pl
                fl = math.floor(vh)
                t = vh - fl
                frac = t + small  # the exact scaled value is fl + frac, to 1e-16
                if frac < 0.0:
                    fl -= 1.0
                    frac += 1.0
                elif frac >= 1.0:
                    fl += 1.0
                    frac -= 1.0
                if fl < 1e14:
                    k -= 1
                    continue
                if fl >= 1e15:
                    k += 1
                    continue
                up = frac > 0.5
                if abs(frac - 0.5) < 1e-9:  # decided exactly, or by CPython
                    if divide:  # the sign of (1/2 - t) * p - rest
                        c = _fma(0.5 - t, p, -rest)
                    elif pl == 0.0:  # the sign of 1/2 - (t + rest)
                        total = t + rest
                        back = total - t
                        c = (0.5 - total) - ((t - (total - back)) + (rest - back))
                    else:  # an inexact power of ten: too close to call
                        return -1
                    up = c < 0.0 or (c == 0.0 and fl % 2.0 == 1.0)  # a tie: to even
                d = np.uint64(fl) + np.uint64(1 if up else 0)
                if d == np.uint64(1_000_000_000_000_000):
                    d = np.uint64(100_000_000_000_000)
                    k += 1
                break
            else:
                return -1
            # the fifteen digits, two at a time
            for m in range(7):
                r = d % hundred
                d //= hundred
                digits[13 - 2 * m] = pairs[2 * r]
                digits[14 - 2 * m] = pairs[2 * r + 1]
            digits[0] = np.uint8(48 + d)
            n = DIGITS
            while n > 1 and digits[n - 1] == 48:
                n -= 1
            if x < 0.0:
                out[pos] = 45
                pos += 1
            if 0 <= k < DIGITS:  # positional, an integer part
                for m in range(k + 1):
                    out[pos] = digits[m] if m < n else 48
                    pos += 1
                if n > k + 1:
                    out[pos] = 46  # "."
                    pos += 1
                    for m in range(k + 1, n):
                        out[pos] = digits[m]
                        pos += 1
            elif -4 <= k < 0:  # positional, "0." and zeros first
                out[pos] = 48
                out[pos + 1] = 46
                pos += 2
                for _ in range(-k - 1):
                    out[pos] = 48
                    pos += 1
                for m in range(n):
                    out[pos] = digits[m]
                    pos += 1
            else:
                out[pos] = digits[0]
                pos += 1
                if n > 1:
                    out[pos] = 46
                    pos += 1
                    for m in range(1, n):
                        out[pos] = digits[m]
                        pos += 1
                out[pos] = 101  # "e"
                out[pos + 1] = 45 if k < 0 else 43
                pos += 2
                e = abs(k)
                if e >= 100:
                    out[pos] = 48 + e // 100
                    pos += 1
                out[pos] = 48 + (e // 10) % 10
                out[pos + 1] = 48 + e % 10
                pos += 2
        out[pos] = 10  # "\n"
        pos += 1
    return pos


def format_rows_python(block: np.ndarray) -> str:
    """The rows of ``block`` as ``%.15g`` CSV lines, by CPython."""
    block = np.asarray(block, dtype=float)
    if block.size == 0:
        return ""
    row = ",".join(["%.15g"] * block.shape[1]) + "\n"
    return (row * block.shape[0]) % tuple(block.ravel().tolist())


def format_rows(block: np.ndarray, *, compiled: bool | None = None) -> str:
    """The rows of a 2-D float array as CSV lines, each number as ``"%.15g" % value``.

    Parameters
    ----------
    block : numpy.ndarray
        Shape (rows, columns); converted to float64.
    compiled : bool, optional
        Use the compiled formatter (True), CPython (False), or as :func:`use_compiled`
        says for this block's numbers (None, the default).  Both give the same text.

    Returns
    -------
    str
        One line a row, numbers separated by commas, each line ending in a newline.
    """
    block = np.ascontiguousarray(block, dtype=float)
    if block.ndim != 2:
        raise ValueError(f"block: must be 2-D, got {block.ndim} dimensions")
    if compiled is None:
        compiled = use_compiled(block.size)
    if not compiled or block.size == 0:
        return format_rows_python(block)
    kernel = _kernel()
    out = np.empty(block.size * _MAX_BYTES + block.shape[0], np.uint8)
    n = kernel(block, *_tables, np.empty(DIGITS, np.uint8), out)
    if n < 0:
        return format_rows_python(block)
    return out[:n].tobytes().decode("ascii")
