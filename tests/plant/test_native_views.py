"""mjcoop.plant.native's compile-time helpers: compiled-only kernels and table views.

References: the kernel's own Python source run by the interpreter (``py_func``), the
arrays the table points at (numpy), and the TypeError a compiled-only kernel promises
where numba would call a missing Python entry (a crash).
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import types

from mjcoop.plant.actuator_blocks import _booster_step, _booster_step_entry
from mjcoop.plant.native import array_in_table, compiled_only
from mjcoop.sim import tick


@compiled_only
def _axpy(a, x, y):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        y[i] += a * x[i]
    return y[0]


@numba.njit
def _call_axpy(a, x, y):  # pragma: no cover - compiled
    return _axpy(a, x, y)


def test_compiled_only_runs_from_compiled_code_as_the_interpreter_does():
    x = np.array([0.1, -2.5, 3.75])
    y_c, y_py = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0])
    assert _call_axpy(0.3, x, y_c) == _axpy.py_func(0.3, x, y_py)
    assert np.array_equal(y_c, y_py)


@pytest.mark.parametrize("kernel", [_axpy, tick.tick, _booster_step])
def test_compiled_only_called_from_python_raises(kernel):
    with pytest.raises(TypeError, match="compiled-only"):
        kernel(*([0] * 3))


def test_the_python_twin_computes_what_the_kernel_source_does():
    prm = np.array([0.9, 0.001, -20.0, 0.95, 0.1, 20.0, 5e6, 5e3, 2e7])
    st_c, st_py = np.array([1e5, 0.0]), np.array([1e5, 0.0])
    buf_c, buf_py = np.zeros(3), np.zeros(3)
    ctr_c, ctr_py = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    for u in (2e6, np.nan, 3e7, -1.0, 5e5):
        p_c = _booster_step_entry(u, st_c, buf_c, ctr_c, 3, prm)
        p_py = _booster_step.py_func(u, st_py, buf_py, ctr_py, 3, prm)
        assert p_c == p_py
    assert np.array_equal(st_c, st_py) and np.array_equal(ctr_c, ctr_py)


_f = array_in_table(types.float64, 1, 0, 2)
_g = array_in_table(types.float64, 2, 4, 3)
_k = array_in_table(types.int64, 1, 7, 2)


@numba.njit
def _views(table):  # pragma: no cover - compiled
    a = _f(table, 1)  # slots 2, 3
    b = _g(table, 0)  # slots 4, 5, 6
    c = _k(table, 0)  # slots 7, 8
    a[0] += 1.0
    b[1, 2] = -4.0
    return a.sum() + b.sum() + c.sum()


def test_table_views_are_the_arrays_the_table_points_at():
    a = np.array([1.0, 2.0, 3.0])
    b = np.arange(6.0).reshape(2, 3)
    c = np.array([10, 20, 30, 40], dtype=np.int64)
    table = np.array([0, 0, a.ctypes.data, a.size, b.ctypes.data, 2, 3, c.ctypes.data,
                      c.size], dtype=np.int64)
    got = _views(table)
    assert a[0] == 2.0 and b[1, 2] == -4.0  # written through the views
    assert got == a.sum() + b.sum() + c.sum()
