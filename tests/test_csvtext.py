"""The compiled CSV formatter writes what CPython's ``"%.15g" % value`` writes, byte for byte."""

from __future__ import annotations

import math

import numpy as np
import pytest

from frictionstage import csvtext


def _python(values) -> str:
    return "".join("%.15g\n" % v for v in values)  # noqa: UP031 - the reference itself


def _check(values) -> None:
    """Every value alone (a one-column block) and the lot in rows of seven."""
    values = np.asarray(values, dtype=float).ravel()
    got = csvtext.format_rows(values[:, None], compiled=True)
    want = _python(values)
    if got != want:
        for g, w, v in zip(got.splitlines(), want.splitlines(), values, strict=True):
            assert g == w, f"{v!r}: {g} instead of {w}"
    n = len(values) // 7 * 7
    block = values[:n].reshape(-1, 7)
    rows = "".join(",".join("%.15g" % v for v in row) + "\n" for row in block)  # noqa: UP031
    assert csvtext.format_rows(block, compiled=True) == rows


def test_random_bit_patterns_over_the_whole_range():
    """Doubles drawn uniformly over their bit patterns: every exponent, subnormals too."""
    bits = np.random.default_rng(1).integers(0, 2**64, size=200_000, dtype=np.uint64)
    values = bits.view(np.float64)
    _check(values[np.isfinite(values)])


def test_values_of_a_trajectory():
    """Magnitudes a run writes: times, positions in metres, forces, small energies."""
    rng = np.random.default_rng(2)
    values = np.concatenate(
        [
            np.arange(0, 20_000) * 1e-6,  # sample times
            np.cumsum(rng.standard_normal(20_000)) * 1e-9,
            rng.standard_normal(20_000) * 10.0 ** rng.integers(-12, 4, 20_000),
        ]
    )
    _check(values)


def test_decimal_boundaries():
    """Powers of ten and their neighbours, and the numbers that round up to the next
    decade (9.999999999999995e k), where the decimal exponent changes."""
    values = []
    for k in range(-323, 309):
        for text in (f"1e{k}", f"9.999999999999995e{k}", f"9.9999999999999949e{k}"):
            x = float(text)
            if math.isfinite(x) and x > 0:
                values += [x, math.nextafter(x, 0.0), math.nextafter(x, math.inf)]
    values = [v for v in values if math.isfinite(v)]
    _check(values + [-v for v in values])


def test_exact_ties_round_to_even():
    """Numbers whose exact value lies halfway between two 15-digit decimals: dyadic
    fractions (2**-22 = 2.384185791015625e-07), integers of 16 digits ending in 5, halves
    between 1e14 and 1e15, and their neighbours."""
    values = [2.0**n for n in range(-1074, 1024)]
    values += [3.0 * 2.0**n for n in range(-1074, 1022)]
    values += [float(10**15 + 10 * i + 5) for i in range(2000)]
    values += [float(1234567890123455 + 10 * i) for i in range(2000)]
    values += [1e14 + i + 0.5 for i in range(2000)]
    values += [float(5 * 10**15 + 10 * i + 5) for i in range(1000)]
    more = [math.nextafter(v, 0.0) for v in values] + [math.nextafter(v, math.inf) for v in values]
    _check(values + more)


def test_zero_signs_integers_and_non_finite():
    values = [0.0, -0.0, 1.0, -1.0, 10.0, 123456789012345.0, 1e15, 1e16]
    values += [5e-324, 2.2250738585072014e-308, 1.7976931348623157e308]
    _check(values)
    special = np.array([[1.0, math.inf], [-math.inf, math.nan]])
    assert csvtext.format_rows(special, compiled=True) == "1,inf\n-inf,nan\n"


def test_the_choice_of_formatter_and_shapes():
    rng = np.random.default_rng(3)
    small = rng.standard_normal((10, 3))
    big = rng.standard_normal((csvtext.COMPILED_FROM // 3 + 1, 3))
    for block in (small, big):
        want = csvtext.format_rows_python(block)
        assert csvtext.format_rows(block) == want
        assert csvtext.format_rows(block, compiled=True) == want
        assert csvtext.format_rows(block, compiled=False) == want
    assert csvtext.format_rows(np.empty((0, 4)), compiled=True) == ""
    assert csvtext.format_rows(np.asfortranarray(small), compiled=True) == (
        csvtext.format_rows_python(small)
    )
    with pytest.raises(ValueError, match="block: must be 2-D"):
        csvtext.format_rows(np.ones(3))


def test_trajectory_writer_chunks(tmp_path):
    """The command's writer, formatting queued chunks in its thread with the compiled
    formatter, writes what CPython writes of the same rows."""
    from frictionstage.cli.runs import TrajectoryWriter

    class Chunk:
        def __init__(self, cols):
            self.cols = cols

        def columns(self):
            return self.cols

    rng = np.random.default_rng(4)
    blocks = [rng.standard_normal((n, 2)) * 1e-6 for n in (3_000, 17, 30_000)]
    path = tmp_path / "t.csv"
    with TrajectoryWriter(path, ["a", "b"], rows=33_017) as writer:
        for b in blocks:
            writer.put(Chunk({"a": b[:, 0], "b": b[:, 1]}))
    text = path.read_text()
    assert text == "a,b\n" + "".join(csvtext.format_rows_python(b) for b in blocks)


_POLICY = """
import sys
import numpy as np
from frictionstage import csvtext
numbers = {"below": csvtext.COMPILED_FROM - 1, "from": csvtext.COMPILED_FROM}[sys.argv[1]]
if csvtext.use_compiled(numbers):
    csvtext.format_rows(np.ones((numbers, 1)))
print(csvtext.use_compiled(numbers), csvtext._compiled is not None)
"""


@pytest.mark.slow  # compiles in an empty cache, in processes of its own
def test_a_long_run_compiles_the_formatter_once(tmp_path):
    """On an empty cache a run of fewer than COMPILED_FROM numbers keeps CPython's
    formatter (no compile); a larger one compiles it and says so; the next one loads it
    without a word."""
    import os
    import subprocess
    import sys

    def run(step):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
        r = subprocess.run([sys.executable, "-c", _POLICY, step], env=env,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        assert r.returncode == 0, r.stderr
        return r.stdout.split(), "compiling the CSV number formatter" in r.stderr

    assert run("below") == (["False", "False"], False)
    assert run("from") == (["True", "True"], True)
    assert run("from") == (["True", "True"], False)
