"""``lend``: borrowed views are the owner's data, through nested tuples and records."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from neurotrack.lend import lend


class _Inner(NamedTuple):
    a: np.ndarray
    scale: float


class _Outer(NamedTuple):
    inner: _Inner
    b: np.ndarray
    pair: tuple


@njit
def _write_through(record, value):
    lent = lend(record)
    lent.inner.a[1] = value * lent.inner.scale
    lent.b[0, 1] = value + 1.0
    lent.pair[1][2] = value + 2.0
    return lent.inner.a.sum() + lent.b.sum() + lent.pair[0][0] + lent.pair[1].sum()


def test_writes_through_a_lent_record_are_the_owners():
    a, b = np.zeros(3), np.zeros((2, 2))
    first, second = np.array([7.0]), np.zeros(4)
    record = _Outer(_Inner(a, 2.0), b, (first, second))
    total = _write_through(record, 5.0)
    assert a.tolist() == [0.0, 10.0, 0.0]
    assert b.tolist() == [[0.0, 6.0], [0.0, 0.0]]
    assert second.tolist() == [0.0, 0.0, 7.0, 0.0] and first.tolist() == [7.0]
    # The lent views read the owner's values (the scalars and shapes are kept).
    assert total == a.sum() + b.sum() + first[0] + second.sum()
