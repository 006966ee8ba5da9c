"""model/batch.py: the one column helper, the flat broadcast of the solvers, the batch size."""

from __future__ import annotations

import numpy as np
import pytest

from topomod.model.batch import batch_size, column, flatten


def test_column_keeps_a_scalar_and_turns_a_sample_axis_into_a_column():
    assert column(2.5).shape == ()
    assert column([1.0, 2.0, 3.0]).shape == (3, 1)
    np.testing.assert_array_equal(column([1, 2]) + np.zeros((2, 4)), [[1.0] * 4, [2.0] * 4])
    assert column(np.ones((2, 3))).shape == (2, 3)  # already per pin: unchanged


@pytest.mark.parametrize("batch, expected", [((), 1), ((7,), 7)])
def test_batch_size(batch, expected):
    assert batch_size(batch) == expected


def test_flatten_broadcasts_to_the_batch_and_keeps_a_trailing_axis():
    np.testing.assert_array_equal(flatten(2.0, (3,)), [2.0, 2.0, 2.0])
    assert flatten(2.0, ()).shape == (1,)
    per_pin = flatten(np.arange(4.0), (3,), (4,))
    assert per_pin.shape == (3, 4) and np.all(per_pin == np.arange(4.0))
    assert flatten(np.array([[True, False]]), (2,), (2,), dtype=None).dtype == bool
    assert flatten(1, (2,)).dtype == float
