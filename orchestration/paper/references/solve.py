"""A whole diagram as one linear system, simulated exactly between the grid points with its
delays cut out (the reference of a co-simulation)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy.linalg import expm

from orchestration.paper.references.lti import Lti, connect
from orchestration.paper.references.models import SOURCE_DEFAULTS, block
from orchestration.paper.references.signals import signal_values

def system_lti(system, record: Optional[Sequence[str]] = None) -> Lti:
    """The whole diagram of ``system`` as one :class:`Lti` (exogenous inputs: the sources'
    ``src`` and the delays' ``w``; outputs: every port of every block, named ``inst.var``)."""
    blocks = []
    ext = []
    for comp in system.components:
        blk = block(comp.model, comp.parameters).prefixed(comp.name)
        blocks.append(blk)
        ext += list(blk.sources)
        ext += [w for _, w, _, _ in blk.delays]
    cons = []
    offsets = {}
    for con in system.connections:
        cons.append((con.src, con.dst, float(con.gain)))
        if con.offset:
            offsets[con.dst] = float(con.offset)
    fed = {c[1] for c in cons} | set(ext)
    # unconnected inputs keep their start value: 0 (all catalogue inputs start at 0) or
    # the value the system sets
    for comp, blk in zip(system.components, blocks):
        for name in blk.inputs:
            if name not in fed:
                local = name.split(".", 1)[1]
                offsets[name] = float(comp.parameters.get(local, 0.0))
                cons.append(("__zero__.y", name, 0.0))
    blocks.append(Lti.static([[0.0]], ["__zero__.u"], ["__zero__.y"]))
    ext.append("__zero__.u")
    outs = [n for b in blocks for n in b.outputs if not n.startswith("__zero__")]
    outs += [n for b in blocks for n in b.inputs if not n.startswith("__zero__") and n not in ext]
    return connect(blocks, cons, ext, outs, offsets)


@dataclass
class ReferenceResult:
    """A reference response: ``time`` and ``values`` keyed by ``"inst.var"``."""

    time: np.ndarray
    values: Dict[str, np.ndarray]

    def get(self, name: str) -> np.ndarray:
        return self.values[name]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    def at(self, name: str, t) -> np.ndarray:
        return np.interp(t, self.time, self.values[name])


def _foh_matrices(A: np.ndarray, B: np.ndarray, h: float):
    """``x+ = Phi x + G0 v(t) + G1 (v(t+h)^- - v(t)^+)`` for v linear over the step."""
    n, m = B.shape
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = A * h
    big[:n, n:n + m] = B * h
    big[n:n + m, n + m:] = np.eye(m)
    E = expm(big)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]


def reference(system, stop_time: float, h: float = 1e-3, record: Optional[Sequence[str]] = None,
              start_time: float = 0.0,
              exogenous: Optional[Mapping[str, Callable[[float, str], float]]] = None
              ) -> ReferenceResult:
    """Simulate the linear reference of ``system`` on the grid ``start + n h``.

    ``exogenous`` may replace a source by a function ``f(t, side)`` (key ``"inst.y"`` of the
    source instance), for example to drive the reference with a recorded signal.
    """
    lti = system_lti(system)
    n_steps = int(round((stop_time - start_time) / h))
    times = start_time + h * np.arange(n_steps + 1)
    ext = lti.inputs  # sources' src, delays' w, __zero__.u, "1"
    nv = len(ext)
    # VR[n]: the inputs' right limits at t_n; VL[n]: their left limits at t_n (n >= 1)
    VR = np.zeros((n_steps + 1, nv))
    VL = np.zeros((n_steps + 1, nv))
    delay_of: Dict[int, Tuple[int, float, float]] = {}
    z_rows = {name: lti.outputs.index(name) for name, _, _, _ in lti.delays}
    for j, name in enumerate(ext):
        if name == "1":
            VR[:, j] = VL[:, j] = 1.0
        elif name == "__zero__.u":
            pass
        elif name in lti.sources:
            inst = name.rsplit(".", 1)[0]
            override = (exogenous or {}).get(f"{inst}.y")
            if override is not None:
                VR[:, j] = [override(t, "right") for t in times]
                VL[1:, j] = [override(t, "left") for t in times[1:]]
            else:
                p = dict(SOURCE_DEFAULTS)
                p.update(lti.sources[name])
                VR[:, j] = signal_values(p, times, "right")
                VL[1:, j] = signal_values(p, times[1:], "left")
        else:
            z, _, theta, y_start = next(d for d in lti.delays if d[1] == name)
            if theta < h * (1 - 1e-9):
                raise ValueError(f"delay {theta} s shorter than the reference step {h} s")
            delay_of[j] = (z_rows[z], theta, y_start)
    for name, _, _, _ in lti.delays:
        if np.any(lti.D[z_rows[name]] != 0.0):
            raise ValueError(f"delay input {name} has a direct feedthrough: not supported")
    Phi, G0, G1 = _foh_matrices(lti.A, lti.B, h)
    nx = lti.nx
    X = np.zeros((n_steps + 1, nx))
    X[0] = lti.initial_state()
    # the input term of every step, x[n+1] = Phi x[n] + W[n]
    W = VR[:-1] @ G0.T + (VL[1:] - VR[:-1]) @ G1.T

    # the recursion x[n+1] = Phi x[n] + W[n] in blocks of L steps: every block's own part
    # (zero start) for all blocks at once (L vectorized steps), then the blocks' starts one
    # after the other (one product with Phi^L each), then every state as Phi^j start + own
    # part.  Hand-written because scipy.signal.dlsim makes the per-step Python loop this
    # replaces (with an extra input product per step); L + N/L Python steps instead of N,
    # the same states to rounding (tests/paper/test_references.py).
    L = 32
    powers = np.empty((L + 1, nx, nx))
    powers[0] = np.eye(nx)
    for j in range(1, L + 1):
        powers[j] = Phi @ powers[j - 1]

    def recur(n0: int, n1: int) -> None:
        nb = (n1 - n0) // L if nx else 0
        if nb >= 2:
            Wb = W[n0:n0 + nb * L].reshape(nb, L, nx)
            own = np.zeros((nb, L + 1, nx))
            for j in range(1, L + 1):
                own[:, j] = own[:, j - 1] @ Phi.T + Wb[:, j - 1]
            starts = np.empty((nb, nx))
            x = X[n0]
            PL = powers[L]
            for b in range(nb):
                starts[b] = x
                x = PL @ x + own[b, L]
            X[n0 + 1:n0 + 1 + nb * L] = (np.einsum("jik,bk->bji", powers[1:], starts)
                                         + own[:, 1:]).reshape(nb * L, nx)
            n0 += nb * L
        x = X[n0]
        for n in range(n0, n1):
            x = Phi @ x + W[n]
            X[n + 1] = x

    if not delay_of:
        recur(0, n_steps)
        V = VR
    else:
        # w(t) = z(t - theta) with theta >= h: in a block of m <= theta/h steps every delayed
        # value the block needs lies in the history already known at the block's start, so a
        # block's delayed inputs are read (vectorized) before the block is stepped
        m = max(1, int(math.floor(min(d[1] for d in delay_of.values()) / h + 1e-9)))
        js = list(delay_of)
        Zc = np.array([lti.C[delay_of[j][0]] for j in js])
        zhist = np.zeros((len(js), n_steps + 1))

        def delayed(k: int, ts: np.ndarray, side: str, n_known: int) -> np.ndarray:
            _, theta, y_start = delay_of[js[k]]
            tau = ts - theta - start_time
            tol = 1e-9 * max(1.0, abs(theta))
            before = (tau < -tol) | ((tau <= tol) if side == "left" else False)
            q = np.maximum(tau, 0.0) / h
            i = np.floor(q + 1e-9).astype(np.int64)
            frac = q - i
            interp = frac > 1e-9
            if np.any(interp[~before] & (i[~before] + 1 > n_known)):
                raise RuntimeError("delay shorter than the step")
            zh = zhist[k]
            i1 = np.minimum(i + 1, n_known)
            val = np.where(interp, zh[i] + frac * (zh[i1] - zh[i]), zh[i])
            return np.where(before, y_start, val)

        known = -1  # zhist is filled up to this index
        n0 = 0
        while True:
            zhist[:, known + 1:n0 + 1] = (X[known + 1:n0 + 1] @ Zc.T).T
            known = n0
            if n0 == n_steps:
                break
            n1 = min(n0 + m, n_steps)
            for k, j in enumerate(js):
                VR[n0:n1, j] = delayed(k, times[n0:n1], "right", known)
                VL[n0 + 1:n1 + 1, j] = delayed(k, times[n0 + 1:n1 + 1], "left", known)
            dv = VR[n0:n1, js]
            W[n0:n1] += dv @ G0[:, js].T + (VL[n0 + 1:n1 + 1, js] - dv) @ G1[:, js].T
            recur(n0, n1)
            n0 = n1
        for k, j in enumerate(js):
            VR[n_steps:, j] = delayed(k, times[n_steps:], "right", known)
        V = VR
    Y = X @ lti.C.T + V @ lti.D.T
    names = list(record) if record else [o for o in lti.outputs]
    values = {name: Y[:, lti.outputs.index(name)] for name in names}
    return ReferenceResult(times, values)
