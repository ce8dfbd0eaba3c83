"""Host helpers: rows of numpy, jax and typed key arrays taken, padded and joined alike."""

from __future__ import annotations

import jax
import numpy as np

from sqevo.utils import concat_rows, pad_rows, take_rows
from tests.helpers import COMPILE, jax_events


def _data(keys):
    return np.asarray(jax.random.key_data(keys))


def test_key_rows_are_the_keys_a_device_gather_gives():
    keys = jax.random.split(jax.random.key(7), 9)
    rows = np.array([4, 0, 0, 8])
    taken = take_rows(keys, rows)
    assert jax.dtypes.issubdtype(taken.dtype, jax.dtypes.prng_key)
    assert jax.random.key_impl(taken) == jax.random.key_impl(keys)
    np.testing.assert_array_equal(_data(taken), _data(keys)[rows])
    np.testing.assert_array_equal(_data(take_rows(keys, slice(3))), _data(keys)[:3])
    # the taken keys draw what the original ones draw
    np.testing.assert_array_equal(jax.random.uniform(taken[0]), jax.random.uniform(keys[4]))
    padded = pad_rows(keys[:3], 5)
    np.testing.assert_array_equal(_data(padded), _data(keys)[[0, 1, 2, 0, 0]])
    joined = concat_rows([keys[:2], keys[5:]])
    np.testing.assert_array_equal(_data(joined), np.concatenate([_data(keys)[:2], _data(keys)[5:]]))
    # numpy arrays go through unchanged
    a = np.arange(6).reshape(3, 2)
    np.testing.assert_array_equal(take_rows(a, [2, 0]), a[[2, 0]])
    np.testing.assert_array_equal(concat_rows([a, a[:1]]), np.concatenate([a, a[:1]]))


def test_taking_key_rows_of_new_counts_compiles_nothing():
    keys = jax.random.split(jax.random.key(1), 64)
    with jax_events(COMPILE) as compiled:
        for n in (3, 5, 17):
            take_rows(keys, np.arange(n))
            pad_rows(take_rows(keys, slice(n)), 32)
            concat_rows([take_rows(keys, slice(n)), keys])
    assert compiled == []
