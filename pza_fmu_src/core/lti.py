"""Exact sampled realization of a continuous LTI system for co-simulation.

A co-simulation slave sees its inputs only at communication points and holds them over each
step (zero-order hold, ZOH).  For a linear time-invariant system

.. math::

    \\dot x = A x + B u, \\qquad y = C x + D u

with ``u`` constant over ``[t, t + h]`` the exact solution is

.. math::

    x(t + h) = A_d x(t) + B_d u, \\qquad
    \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix}
    = \\exp\\left(h \\begin{bmatrix} A & B \\\\ 0 & 0 \\end{bmatrix}\\right),

so a step of any size is exact (no integration error), and the output at a communication point
``y = C x + D u`` is evaluated from the *current* input (direct feedthrough).

With a first-order hold, ``u(t) = u + \\dot u\\,(t - t_n)`` over the step (the FMUs' ``*_rate``
inputs), the exact solution is

.. math::

    x(t + h) = A_d x(t) + B_d u + B_r \\dot u, \\qquad
    \\begin{bmatrix} A_d & B_d & B_r \\\\ 0 & I & h I \\\\ 0 & 0 & I \\end{bmatrix}
    = \\exp\\left(h \\begin{bmatrix} A & B & 0 \\\\ 0 & 0 & I \\\\ 0 & 0 & 0
    \\end{bmatrix}\\right),

``B_r = \\int_0^h e^{A(h-s)} B\\, s\\, ds`` (the same map as
``scipy.signal.cont2discrete(method='foh')``, written for a slope instead of the end value).

:class:`Realization` holds ``A, B, C, D`` and a bounded cache of ``(A_d, B_d)`` per step size;
:class:`LTI` is a realization plus a state vector.  The hot path (:meth:`LTI.output`,
:meth:`LTI.advance`) is plain Python floats and lists: for the 2-4 states of a controller that is
several times faster than numpy, whose per-call overhead dominates at this size.

numpy and scipy only (python-control is far too heavy to import inside an FMU).
"""
from __future__ import annotations

from operator import mul
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.linalg import expm

__all__ = ["Realization", "LTI", "quantize_step"]

_Rows = List[List[float]]


def quantize_step(h: float) -> float:
    """``h`` rounded to 12 significant digits.

    Step sizes that differ only by rounding (``(t + h) - t`` is not always ``h``) then share one
    cached discretization.  The relative change of ``h`` is below 5e-13, far below any accuracy
    that matters for a controller.
    """
    return float(f"{h:.11e}")


def tf2ss(num: np.ndarray, den: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     np.ndarray]:
    """The controller canonical form of ``num(s)/den(s)``, SISO, ``den`` of degree >= 1: the
    matrices :func:`scipy.signal.tf2ss` returns, the same operations in the same order
    (tests/test_controllers_core.py compares them bit for bit).  Written out because importing
    scipy.signal is slow and every host that loads a controller FMU paid it (the build too:
    the model description's start values build the core; docs/performance.md, section 5b).

    As scipy's ``normalize``: both divided by ``den[0]``, then the numerator's leading
    coefficients that are zero to 1e-14 dropped (at least one kept).
    """
    num = np.asarray(num, dtype=float) / den[0]
    den = np.asarray(den, dtype=float) / den[0]
    lead = 0
    while lead < num.size - 1 and abs(num[lead]) <= 1e-14:
        lead += 1
    num = num[lead:]
    n = den.size
    num = np.concatenate([np.zeros(n - num.size), num])
    A = np.vstack([-den[1:][None, :], np.eye(n - 2, n - 1)])
    B = np.eye(n - 1, 1)
    C = (num[1:] - np.outer(num[:1], den[1:])[0])[None, :]
    D = np.array([[num[0]]])
    return A, B, C, D


class Realization:
    """A continuous-time state-space realization ``(A, B, C, D)`` with a ZOH discretization cache.

    Parameters
    ----------
    A, B, C, D : array_like
        Shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``; ``n`` may be 0 (a static gain).
    cache_size : int
        How many step sizes keep their discretization (oldest dropped first).  A fixed-step
        master needs one; a Smith predictor with a delay that is not a multiple of the step two
        or three.
    """

    def __init__(self, A, B, C, D, cache_size: int = 64):
        D = np.atleast_2d(np.asarray(D, dtype=float))
        p, m = D.shape
        A = np.asarray(A, dtype=float)
        n = A.shape[0] if A.size else 0
        A = A.reshape(n, n)
        B = np.asarray(B, dtype=float).reshape(n, m)
        C = np.asarray(C, dtype=float).reshape(p, n)
        for name, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(mat)):
                raise ValueError(f"state-space matrix {name} has non-finite entries: {mat!r}")
        self.A, self.B, self.C, self.D = A, B, C, D
        self.n, self.m, self.p = n, m, p
        # output rows [C_i | D_i], applied to the list x + u
        self.out_rows: _Rows = [[float(v) for v in row] for row in np.hstack([C, D])]
        self._cache: Dict[float, _Rows] = {}
        self._exact: Dict[float, _Rows] = {}
        self._cache_size = int(cache_size)
        self._foh_cache: Dict[float, _Rows] = {}
        self._foh_exact: Dict[float, _Rows] = {}

    @classmethod
    def from_tf(cls, num: Sequence[float], den: Sequence[float], **kw) -> "Realization":
        """SISO realization of ``num(s)/den(s)`` (coefficients, highest power first).

        The controller canonical form of :func:`scipy.signal.tf2ss` (:func:`tf2ss`); ``den``
        must have degree >= that of ``num`` (a proper transfer function).
        """
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if den.size == 0:
            raise ValueError("transfer function denominator is zero")
        if num.size > den.size:
            raise ValueError(f"transfer function is improper: numerator degree {num.size - 1} > "
                             f"denominator degree {den.size - 1}")
        if num.size == 0:
            num = np.zeros(1)
        if den.size == 1:
            return cls(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                       [[num[-1] / den[0]]], **kw)
        A, B, C, D = tf2ss(num, den)
        return cls(A, B, C, D, **kw)

    def discretize(self, h: float) -> Tuple[np.ndarray, np.ndarray]:
        """Exact ZOH discretization ``(A_d, B_d)`` for step ``h`` (not cached)."""
        n, m = self.n, self.m
        M = np.zeros((n + m, n + m))
        M[:n, :n] = self.A * h
        M[:n, n:] = self.B * h
        E = expm(M)
        return E[:n, :n], E[:n, n:]

    def discretize_foh(self, h: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact first-order-hold discretization ``(A_d, B_d, B_r)`` for step ``h`` (not
        cached): ``x(t+h) = A_d x + B_d u + B_r du`` for ``u(s) = u + du (s - t)``."""
        n, m = self.n, self.m
        M = np.zeros((n + 2 * m, n + 2 * m))
        M[:n, :n] = self.A * h
        M[:n, n:n + m] = self.B * h
        M[n:n + m, n + m:] = np.eye(m) * h
        E = expm(M)
        return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]

    def rows_foh(self, h: float) -> _Rows:
        """Rows ``[A_d,i | B_d,i | B_r,i]`` for step ``h``, cached like :meth:`rows`."""
        rows = self._foh_exact.get(h)
        if rows is None:
            q = quantize_step(h)
            rows = self._foh_cache.get(q)
            if rows is None:
                Ad, Bd, Br = self.discretize_foh(q)
                rows = [[float(v) for v in row] for row in np.hstack([Ad, Bd, Br])]
                if len(self._foh_cache) >= self._cache_size:
                    del self._foh_cache[next(iter(self._foh_cache))]
                self._foh_cache[q] = rows
            if len(self._foh_exact) >= 4 * self._cache_size:
                self._foh_exact.clear()
            self._foh_exact[h] = rows
        return rows

    def rows(self, h: float) -> _Rows:
        """Rows ``[A_d,i | B_d,i]`` for step ``h``, from the cache when possible.

        Two bounded caches: by the exact ``h`` (the hot path: one dict look-up) and by ``h``
        rounded with :func:`quantize_step` (so that step sizes differing by rounding share one
        matrix exponential).  The exact one is simply emptied when full; the rounded one drops
        its oldest entry.
        """
        rows = self._exact.get(h)
        if rows is None:
            q = quantize_step(h)
            rows = self._cache.get(q)
            if rows is None:
                Ad, Bd = self.discretize(q)
                rows = [[float(v) for v in row] for row in np.hstack([Ad, Bd])]
                if len(self._cache) >= self._cache_size:
                    del self._cache[next(iter(self._cache))]
                self._cache[q] = rows
            if len(self._exact) >= 4 * self._cache_size:
                self._exact.clear()
            self._exact[h] = rows
        return rows


class LTI:
    """A :class:`Realization` and its state: the hot path of every linear controller.

    ``output(u)`` is ``C x + D u`` for the current state and input; ``advance(u, h)`` moves the
    state exactly over a step of length ``h`` with ``u`` held, ``advance_foh(u, du, h)`` with
    ``u`` ramping at the slope ``du``.  Inputs and outputs are lists (or
    tuples) of floats.
    """

    __slots__ = ("sys", "x")

    def __init__(self, realization: Realization, x0: Optional[Sequence[float]] = None):
        self.sys = realization
        self.x: List[float] = [0.0] * realization.n if x0 is None else [float(v) for v in x0]
        if len(self.x) != realization.n:
            raise ValueError(f"state has {len(self.x)} entries, the realization {realization.n}")

    @classmethod
    def from_ss(cls, A, B, C, D, **kw) -> "LTI":
        return cls(Realization(A, B, C, D, **kw))

    @classmethod
    def from_tf(cls, num, den, **kw) -> "LTI":
        return cls(Realization.from_tf(num, den, **kw))

    def output(self, u: Sequence[float]) -> List[float]:
        xu = self.x + list(u)
        return [sum(map(mul, row, xu)) for row in self.sys.out_rows]

    def advance(self, u: Sequence[float], h: float) -> None:
        if self.sys.n:
            xu = self.x + list(u)
            self.x = [sum(map(mul, row, xu)) for row in self.sys.rows(h)]

    def advance_foh(self, u: Sequence[float], du: Sequence[float], h: float) -> None:
        """Move the state exactly over ``h`` with the input ``u + du (s - t)`` (first-order
        hold: ``du`` is the slope over the step)."""
        if self.sys.n:
            xu = self.x + list(u) + list(du)
            self.x = [sum(map(mul, row, xu)) for row in self.sys.rows_foh(h)]

    def reset(self) -> None:
        self.x = [0.0] * self.sys.n

    def get_state(self) -> List[float]:
        return list(self.x)

    def set_state(self, state: Sequence[float]) -> None:
        if len(state) != self.sys.n:
            raise ValueError(f"state has {len(state)} entries, the realization {self.sys.n}")
        self.x = [float(v) for v in state]
