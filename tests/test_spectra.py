"""The set comparison of tests/spectra.py: order-free, and it fails on a wrong set."""

import numpy as np
import pytest

from spectra import assert_same_set


def test_a_conjugate_pair_in_either_order_is_the_same_set():
    pair = np.array([-1.0 + 2.0j, -1.0 + 1e-9 - 2.0j, -3.0])
    assert_same_set(pair, pair[[1, 2, 0]].conj(), rtol=1e-6)


def test_a_moved_value_or_a_repeated_one_is_refused():
    with pytest.raises(AssertionError, match="apart"):
        assert_same_set([-1.0, -2.0], [-1.0, -2.1], rtol=1e-3)
    with pytest.raises(AssertionError, match="apart"):  # {-1, -1} is not {-1, -2}
        assert_same_set([-1.0, -1.0], [-1.0, -2.0], rtol=1e-3)
    with pytest.raises(AssertionError, match="against"):
        assert_same_set([-1.0], [-1.0, -2.0])
