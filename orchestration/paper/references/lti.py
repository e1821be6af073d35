"""A small LTI algebra with named inputs and outputs: realizations, parallel and
feedback connection (numpy only; the references' building blocks)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

__all__ = ["Lti", "connect", "tf_lti", "parallel"]


@dataclass
class Lti:
    """``x' = A x + B u``, ``y = C x + D u`` with named inputs and outputs.

    ``ext`` names inputs fed from outside the linear system (signal sources, delay outputs);
    ``delays`` lists ``(z_output, w_input, theta, y_start)``: ``w(t) = z(t - theta)``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: List[str]
    outputs: List[str]
    x0: Optional[np.ndarray] = None
    delays: List[Tuple[str, str, float, float]] = field(default_factory=list)
    sources: Dict[str, Dict[str, float]] = field(default_factory=dict)  # ext input -> signal

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @staticmethod
    def static(D, inputs, outputs) -> "Lti":
        D = np.atleast_2d(np.asarray(D, float))
        return Lti(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D,
                   list(inputs), list(outputs))

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.nx) if self.x0 is None else np.asarray(self.x0, float)

    def prefixed(self, prefix: str) -> "Lti":
        p = lambda names: [f"{prefix}.{n}" for n in names]  # noqa: E731
        return Lti(self.A, self.B, self.C, self.D, p(self.inputs), p(self.outputs), self.x0,
                   [(f"{prefix}.{z}", f"{prefix}.{w}", th, ys) for z, w, th, ys in self.delays],
                   {f"{prefix}.{k}": v for k, v in self.sources.items()})


def tf_lti(num: Sequence[float], den: Sequence[float], inp: str, out: str) -> Lti:
    """Observable canonical realization of a proper SISO transfer function (numpy only)."""
    num = np.atleast_1d(np.asarray(num, float))
    den = np.atleast_1d(np.asarray(den, float))
    n = len(den) - 1
    if len(num) > len(den):
        raise ValueError(f"transfer function {num}/{den} is improper")
    num = np.concatenate([np.zeros(len(den) - len(num)), num]) / den[0]
    den = den / den[0]
    d = num[0]
    b = num[1:] - d * den[1:]
    if n == 0:
        return Lti.static([[d]], [inp], [out])
    A = np.zeros((n, n))
    A[:, 0] = -den[1:]
    A[:-1, 1:] = np.eye(n - 1)
    B = b.reshape(n, 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return Lti(A, B, C, np.array([[d]]), [inp], [out])


def parallel(blocks: Sequence[Lti], inp: str, out: str) -> Lti:
    """Sum of SISO blocks with a common input."""
    A = _blkdiag([b.A for b in blocks])
    B = np.vstack([b.B for b in blocks]) if A.size else np.zeros((0, 1))
    C = np.hstack([b.C for b in blocks]) if A.size else np.zeros((1, 0))
    D = np.array([[sum(float(b.D[0, 0]) for b in blocks)]])
    return Lti(A, B.reshape(-1, 1), C.reshape(1, -1), D, [inp], [out])


def _blkdiag(mats: Sequence[np.ndarray]) -> np.ndarray:
    n = sum(m.shape[0] for m in mats)
    out = np.zeros((n, n))
    k = 0
    for m in mats:
        s = m.shape[0]
        out[k:k + s, k:k + s] = m
        k += s
    return out


def connect(blocks: Sequence[Lti], connections: Sequence[Tuple[str, str, float]],
            inputs: Sequence[str], outputs: Sequence[str],
            offsets: Optional[Mapping[str, float]] = None) -> Lti:
    """Interconnect named blocks.

    ``connections``: ``(src_output, dst_input, gain)``; every block input is either a connection
    destination or one of ``inputs`` (the composite's inputs, by the block input's own name);
    ``outputs`` are block outputs or block inputs (``"inst.u"``).  The algebraic part
    ``u = K y + E v`` is solved once: ``y = (I - D K)^{-1} (C x + D E v)``.
    """
    in_names = [n for b in blocks for n in b.inputs]
    out_names = [n for b in blocks for n in b.outputs]
    if len(set(in_names)) != len(in_names) or len(set(out_names)) != len(out_names):
        raise ValueError("duplicate signal names in connect()")
    ii = {n: i for i, n in enumerate(in_names)}
    oi = {n: i for i, n in enumerate(out_names)}
    A = _blkdiag([b.A for b in blocks])
    nx, nu, ny = A.shape[0], len(in_names), len(out_names)
    B = np.zeros((nx, nu))
    C = np.zeros((ny, nx))
    D = np.zeros((ny, nu))
    xo = uo = yo = 0
    x0 = []
    for b in blocks:
        B[xo:xo + b.nx, uo:uo + len(b.inputs)] = b.B
        C[yo:yo + len(b.outputs), xo:xo + b.nx] = b.C
        D[yo:yo + len(b.outputs), uo:uo + len(b.inputs)] = b.D
        x0.append(b.initial_state())
        xo += b.nx
        uo += len(b.inputs)
        yo += len(b.outputs)
    K = np.zeros((nu, ny))
    E = np.zeros((nu, len(inputs) + 1))  # last column: the constant 1 (connection offsets)
    fed = set()
    for src, dst, gain in connections:
        if dst in fed:
            raise ValueError(f"input {dst} connected twice")
        fed.add(dst)
        K[ii[dst], oi[src]] += gain
    for j, name in enumerate(inputs):
        if name in fed:
            raise ValueError(f"{name} is both connected and an input")
        E[ii[name], j] = 1.0
        fed.add(name)
    for name, value in (offsets or {}).items():
        E[ii[name], -1] += value
    missing = set(in_names) - fed
    if missing:
        raise ValueError(f"unconnected inputs in connect(): {sorted(missing)}")
    M = np.linalg.inv(np.eye(ny) - D @ K)
    Ay = M @ C                      # y = Ay x + By v
    By = M @ D @ E
    Acl = A + B @ K @ Ay
    Bcl = B @ K @ By + B @ E
    Au = K @ Ay                     # u = Au x + Bu v
    Bu = K @ By + E
    sel_C, sel_D = [], []
    for name in outputs:
        if name in oi:
            sel_C.append(Ay[oi[name]])
            sel_D.append(By[oi[name]])
        elif name in ii:
            sel_C.append(Au[ii[name]])
            sel_D.append(Bu[ii[name]])
        else:
            raise ValueError(f"unknown signal {name} in connect() outputs")
    Cc = np.array(sel_C).reshape(len(outputs), nx)
    Dc = np.array(sel_D).reshape(len(outputs), len(inputs) + 1)
    # fold the constant input into the model: an extra input named "1" that is always 1
    delays = [d for b in blocks for d in b.delays]
    sources = {k: v for b in blocks for k, v in b.sources.items()}
    return Lti(Acl, Bcl, Cc, Dc, list(inputs) + ["1"], list(outputs),
               np.concatenate(x0) if x0 else np.zeros(0), delays, sources)
