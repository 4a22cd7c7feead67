"""The arithmetic of the task's formulas for one vehicle (Python floats) or many (numpy arrays), with the same bits.

agent/mdp/task.py and agent/mdp/rewards.py write each formula once, over an ``ops`` namespace: :data:`FLOATS`
for one vehicle — math's functions and Python's conditionals, a few microseconds a control step —
or :data:`ARRAYS` for the rows of n vehicles at once — numpy, whose per-call cost would otherwise
make one vehicle several times slower. IEEE arithmetic (+ − × ÷, √) gives the same bits either
way; for arrays numpy's transcendental functions are used only where they give math's bits on a
probe of arguments (as on x86-64 with glibc), else math's own element by element (as
sitl.dynamics.array_trig does for the vehicle). So a vehicle's rewards and episode ends are the
same bits whether it steps alone or beside others (tests/test_rows.py).
"""
from __future__ import annotations

import bisect
import math

import numpy as np


def _agreeing(np_fn, math_fn, probe) -> object:
    """numpy's ``np_fn`` if it gives ``math_fn``'s bits on every ``probe`` argument, else ``math_fn``
    element by element (a float64 array out)."""
    if np.array_equal(np_fn(probe), np.array([math_fn(x) for x in probe])):
        return np_fn
    elementwise = np.frompyfunc(math_fn, 1, 1)
    return lambda x: elementwise(x).astype(np.float64)


class FLOATS:
    """One vehicle's numbers: Python floats and bools."""
    sqrt, sin, cos, tan, degrees, radians = math.sqrt, math.sin, math.cos, math.tan, math.degrees, math.radians
    tanh = np.tanh           # numpy's on a float: the bits of its array loop (the observation has always used it)

    @staticmethod
    def acos_clipped(x):
        """acos of ``x`` clipped to [−1, 1] (rounding may put a cosine just outside)."""
        return math.acos(min(1.0, max(-1.0, x)))

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    @staticmethod
    def divide_where(a, b, ok):
        """a / b where ``ok``, else 0."""
        return a / b if ok else 0.0

    maximum = staticmethod(max)

    @staticmethod
    def step_index(edges, x):
        """The index of the interval of sorted ``edges`` that ``x`` falls in (bisect_right)."""
        return bisect.bisect_right(edges, x)

    @staticmethod
    def add_where(r, value, condition):
        """``r`` + ``value`` where ``condition``, ``r`` itself elsewhere (no + 0.0 that would turn −0.0 into 0.0)."""
        return r + value if condition else r

    @staticmethod
    def any(condition) -> bool:
        return bool(condition)

    @staticmethod
    def code(value):
        return int(value)


_PROBE = np.concatenate([np.linspace(-7.0, 7.0, 2001), np.geomspace(1e-12, 1.0, 300), -np.geomspace(1e-12, 1.0, 300)])


class ARRAYS:
    """Many vehicles' numbers: float64 and bool arrays, one element per vehicle."""
    sqrt, degrees, radians, tanh = np.sqrt, np.degrees, np.radians, np.tanh
    sin = _agreeing(np.sin, math.sin, _PROBE)
    cos = _agreeing(np.cos, math.cos, _PROBE)
    tan = _agreeing(np.tan, math.tan, _PROBE)
    _acos = _agreeing(np.arccos, math.acos, np.clip(_PROBE, -1.0, 1.0))

    @staticmethod
    def acos_clipped(x):
        return ARRAYS._acos(np.minimum(1.0, np.maximum(-1.0, x)))

    where = staticmethod(np.where)

    @staticmethod
    def divide_where(a, b, ok):
        return np.divide(a, b, out=np.zeros(np.shape(a)), where=ok)

    maximum = staticmethod(np.maximum)

    @staticmethod
    def step_index(edges, x):
        return np.searchsorted(np.asarray(edges, dtype=np.float64), x, side="right")

    @staticmethod
    def add_where(r, value, condition):
        r = np.array(r, dtype=np.float64)          # its own copy, added to in place where the condition holds
        if np.count_nonzero(condition):            # (count_nonzero: the cheap any)
            np.add(r, value, out=r, where=condition)
        return r

    @staticmethod
    def any(condition) -> bool:
        return bool(np.count_nonzero(condition))

    @staticmethod
    def code(value):
        return np.asarray(value, dtype=np.int8)


def ops_for(x):
    """:data:`FLOATS` for a number, :data:`ARRAYS` for an array (or a list of numbers)."""
    return FLOATS if isinstance(x, (float, int)) and not isinstance(x, bool) else ARRAYS
