"""The CSV writer's numpy formatting (master/float_text.py) writes exactly the text of ``repr``
(issue 29): the results CSV must stay byte-identical and read back bit for bit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from wmr_cosim.master.float_text import BLOCK_VALUES, csv_lines


def repr_lines(values: np.ndarray) -> bytes:
    return "".join(",".join(map(repr, row)) + "\n" for row in values.tolist()).encode()


def edge_values() -> np.ndarray:
    """Zeros, specials, subnormals, the range ends of the fast path, powers of two and ten with
    their neighbours, integers around 2**52 and 2**53, short decimals."""
    vals = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
            0.0001, 1e-05, 9999999999999998.0, 1e16, 2.0 ** 52, 2.0 ** 52 + 1, 2.0 ** 53, 2.0 ** 51 + 0.5,
            0.24000000000000002, 0.1, 0.5, 9.5, 1e-14, 1e-15, 123456789012345.6]
    for e in range(-25, 25):
        v = 10.0 ** e
        vals += [v, np.nextafter(v, 0), np.nextafter(v, np.inf)]
    for e in range(-70, 70):
        v = 2.0 ** e
        vals += [v, np.nextafter(v, 0), np.nextafter(v, np.inf)]
    vals = np.array(vals)
    return np.concatenate([vals, -vals])


@pytest.mark.parametrize("n_cols", [1, 7, 41])
def test_edge_values_are_written_as_repr_writes_them(n_cols):
    vals = edge_values()
    vals = np.resize(vals, (len(vals) + n_cols - 1) // n_cols * n_cols).reshape(-1, n_cols)
    assert csv_lines(vals) == repr_lines(vals)


@pytest.mark.parametrize("kind", ["bits", "log-uniform", "unit", "short decimals", "integers", "time grid"])
def test_random_values_are_written_as_repr_writes_them(kind):
    rng = np.random.default_rng(29)
    n = 3 * BLOCK_VALUES + 123   # several blocks and a short one
    if kind == "bits":
        x = rng.integers(0, 2 ** 64, n, dtype=np.uint64).view(np.float64)
    elif kind == "log-uniform":
        x = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-20, 18, n)
    elif kind == "unit":
        x = rng.random(n)
    elif kind == "short decimals":
        x = rng.integers(-10 ** 6, 10 ** 6, n) / 10.0 ** rng.integers(0, 12, n)
    elif kind == "integers":
        x = rng.integers(-2 ** 54, 2 ** 54, n).astype(np.float64)
    else:
        x = np.arange(n) * 1e-3
    vals = x[: n // 41 * 41].reshape(-1, 41)
    assert csv_lines(vals) == repr_lines(vals)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(1, 6)),
              elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_any_block_is_written_as_repr_writes_it(vals):
    assert csv_lines(vals) == repr_lines(vals)


def test_an_empty_block_is_no_text():
    assert csv_lines(np.zeros((0, 3))) == b""
