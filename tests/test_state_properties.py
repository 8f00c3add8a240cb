"""Properties of the fitted snapshot (:mod:`sklearn_acil._state`) that its users rely on."""

import numpy as np

from sklearn_acil import _state


def test_read_only_keeps_only_a_frozen_c_ordered_array_of_its_own():
    frozen = np.arange(6.0)
    frozen.setflags(write=False)
    assert _state._read_only(frozen) is frozen
    for array in (
        np.arange(6.0),  # writeable
        np.arange(12.0).reshape(3, 4)[:, ::2],  # not C-ordered
        frozen[1:],  # a view of another array's memory
    ):
        if array.base is not None:
            array.setflags(write=False)
        result = _state._read_only(array)
        assert result is not array and not np.shares_memory(result, array)
        assert not result.flags.writeable and result.flags.c_contiguous and result.base is None
        np.testing.assert_array_equal(result, array)
