r"""Monolithic references of the paper's loops, independent of the FMU cores.

A reference is computed from the *same system description* a co-simulation runs (a
:class:`~orchestration.engine.system.System`), but each catalogue model is replaced by its linear
equations written here from the paper (hysteresis off) and the whole diagram is simulated as
one linear system.  Nothing in this module imports :mod:`pza_fmu_src`; the only things it shares
with the FMUs are the published interface (model names, ports, parameter names and defaults of
the README and docs/fmus.md, the documented signal conventions).

Models (section 2-4 of the paper):

* ``PiezoActuator`` (eq. 22, hysteresis off): :math:`M\ddot x + D\dot x + K x = T u`;
* ``MIMCController`` (eq. 6/8 and eq. 19):
  :math:`u = (K_p + K_i/s + K_d s/(T_f s+1) + K_{dd} s^2/(T_f s+1)^2)(r-y)` with
  :math:`\alpha' = \alpha + \Delta T/2`, :math:`K_i = 1/(k\alpha')`,
  :math:`K_p = (\tau_s + \Delta T/2)/(k\alpha')`, :math:`K_d = (\tau_p + \tau_s\Delta T/2)/(k\alpha')`,
  :math:`K_{dd} = \tau_p \Delta T/2/(k\alpha')` (the numerator of eq. 19 expanded);
* ``IMCController`` (Fig. 1, eq. 1): :math:`u = Q(r - y + y_m)`, :math:`y_m = \tilde G_m u`,
  :math:`Q = \tilde G^{-1}/(\alpha s+1)^n` (n >= 2, proper); :math:`\tilde G_m` is the
  inverted model or its own (``own_model``), delayed by ``model_delay`` exactly or by
  ``control.pade`` of order ``delay_model``;
* ``SmithPredictorMIMC`` (Fig. 6c): :math:`u = C_{M-IMC}(r - y_p)`,
  :math:`y_p = y + \hat y(t) - \hat y(t-\theta_m)`, :math:`\hat y = \tilde G u`; the delayed
  model exact, or ``\tilde G`` times ``control.pade(theta_m, delay_model)``;
* ``PIDController``: :math:`u = (K_p + K_i/s + K_d s/(T_f s+1))(r-y)` (no limits);
* ``TransportDelay``: :math:`y(t) = u(t-\theta)`, ``y_start`` before; ``Sum``; ``SignalSource``.

Delays are exact: the diagram is cut at every delay (its input becomes an output ``z`` of the
delay-free rest, its output an input ``w``), the delay-free rest is discretized exactly on a fine
grid of step ``h`` (matrix exponential, inputs linear between grid points with their left and
right limits, so a step or pulse edge on the grid is exact), and ``w(t) = z(t - theta)`` is read
from the stored history of ``z`` (linear interpolation; exact when ``theta`` is a multiple of
``h``).  The only approximation is the linear interpolation of the delayed signal between grid
points, an error of order ``h^2`` times its second derivative; with ``h`` = 1 ms on loops whose
time constants are seconds the references are accurate to better than 1e-6 of the signal.  This
is preferred to a Pade approximation because several loops of the paper keep a high-frequency
loop gain of order one through the delay (M-IMC with a design delay: ``|L(j oo)| =
(dT/2)/(alpha + dT/2)``), where a rational approximation of ``e^{-theta s}`` is wrong at every
echo of the delay.  :func:`pade_delay_tf` (python-control's ``pade``) is kept for
cross-checks of the delay-free parts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy.linalg import expm
from orchestration.components import catalogue

__all__ = [
    "DEFAULTS", "Lti", "ReferenceResult", "reference", "signal_value", "signal_values",
    "mimc_gains_paper",
    "plant_tf", "loop_at_delay", "delay_margin", "mimc_unit_step", "pade_delay_tf",
           "pade_coefficients",
]

#: Parameter defaults of the catalogue (the paper's values, typed from the paper: not imported
#: from the FMU sources; tests/test_catalogue.py compares them with the built FMUs)
DEFAULTS: Dict[str, Dict[str, float]] = {
    "PiezoActuator": dict(M=0.1828, D=190.154, K=119206.85, T=0.0336, x0=0.0, v0=0.0,
                          hysteresis=True),
    "TransportDelay": dict(delay=0.0, y_start=0.0),
    "PIDController": dict(Kp=0.0, Ki=0.0, Kd=0.0, Tf=1e-4, u_min=-1e30, u_max=1e30),
    "MIMCController": dict(k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
                           design_delay=0.0, Tf=1e-4),
    "IMCController": dict(k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
                          filter_order=2, own_model=False, k_model=2.8186e-7,
                          tau_prod_model=1.5334e-6, tau_sum_model=1.5951e-3, model_delay=0.0,
                          delay_model=0),
    "SmithPredictorMIMC": dict(k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
                               model_delay=0.0, Tf=1e-4, delay_model=0),
    "SignalSource": dict(waveform=1, amplitude=1.0, offset=0.0, start_time=0.0, width=1.0,
                         frequency=1.0, phase=0.0, noise_power=0.1, sample_time=0.1, seed=23341),
    "Sum": dict(k1=1.0, k2=1.0, k3=0.0),
    "HysteresisCompensator": dict(M=0.1828, D=190.154, K=119206.85, T=0.0336),
}


# ====================================================================== a small LTI with names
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


def _tf_lti(num: Sequence[float], den: Sequence[float], inp: str, out: str) -> Lti:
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


def _parallel(blocks: Sequence[Lti], inp: str, out: str) -> Lti:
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


# ====================================================================== the paper's models
def mimc_gains_paper(k: float, tau_prod: float, tau_sum: float, alpha: float,
                     design_delay: float = 0.0) -> Dict[str, float]:
    """PID gains of the M-IMC from eq. 8 (``design_delay`` = 0) and eq. 19 expanded."""
    a = alpha + 0.5 * design_delay
    h = 0.5 * design_delay
    return {"Kp": (tau_sum + h) / (k * a), "Ki": 1.0 / (k * a),
            "Kd": (tau_prod + tau_sum * h) / (k * a), "Kdd": tau_prod * h / (k * a)}


def plant_tf(M=0.1828, D=190.154, K=119206.85, T=0.0336):
    """Eq. 31 as a python-control transfer function ``T/(M s^2 + D s + K)`` [m/V]."""
    import control

    return control.tf([T], [M, D, K])


def _pid_lti(Kp, Ki, Kd, Tf, Kdd=0.0, inp="e", out="u") -> Lti:
    terms = [Lti.static([[Kp]], [inp], [out])]
    if Ki:
        terms.append(_tf_lti([Ki], [1.0, 0.0], inp, out))
    if Kd:
        terms.append(_tf_lti([Kd / Tf, 0.0], [1.0, 1.0 / Tf], inp, out))
    if Kdd:
        terms.append(_tf_lti([Kdd / Tf ** 2, 0.0, 0.0], [1.0, 2.0 / Tf, 1.0 / Tf ** 2], inp, out))
    return _parallel(terms, inp, out)


def _model_lti(k, tau_prod, tau_sum, inp="u", out="y") -> Lti:
    """``k/(tau_p s^2 + tau_s s + 1)`` in the physical states (y, y')."""
    if tau_prod == 0.0:
        return _tf_lti([k], [tau_sum, 1.0], inp, out)
    A = np.array([[0.0, 1.0], [-1.0 / tau_prod, -tau_sum / tau_prod]])
    B = np.array([[0.0], [k / tau_prod]])
    return Lti(A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1)), [inp], [out])


def pade_coefficients(theta: float, order: int) -> Tuple[np.ndarray, np.ndarray]:
    """The diagonal Pade approximation of ``e^{-theta s}`` as ``(num, den)``, descending
    powers of s, from the closed form c_k = (2n - k)! n! / ((2n)! k! (n - k)!):
    num = sum c_k (-theta s)^k, den = sum c_k (theta s)^k.  Written here from the formula
    (neither python-control's ``pade``, whose import is slow, nor the FMUs' ``core/pade.py``);
    the tests compare the three."""
    if int(order) != order or order < 1:
        raise ValueError(f"Pade order {order!r} must be an integer >= 1")
    n = int(order)
    c = [math.factorial(2 * n - k) * math.factorial(n)
         / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
         for k in range(n + 1)]
    num = np.array([c[k] * (-theta) ** k for k in range(n, -1, -1)])
    den = np.array([c[k] * theta ** k for k in range(n, -1, -1)])
    return num, den


def _pade_model_lti(k, tau_prod, tau_sum, theta, order, inp, out) -> Lti:
    """``k/(tau_p s^2 + tau_s s + 1)`` times the Pade approximation of ``e^{-theta s}``
    (:func:`pade_coefficients`; strictly proper)."""
    num, den = pade_coefficients(theta, order)
    return _tf_lti(np.polymul([k], num), np.polymul([tau_prod, tau_sum, 1.0], den), inp, out)


def _error_controller(ctrl: Lti) -> Lti:
    """``u = ctrl(r - y)`` with inputs r, y."""
    return connect([Lti.static([[1.0, -1.0]], ["r", "y"], ["e"]),
                    Lti(ctrl.A, ctrl.B, ctrl.C, ctrl.D, ["e_in"], ["u"])],
                   [("e", "e_in", 1.0)], ["r", "y"], ["u"])._drop_const()


def _drop_const(self: Lti) -> Lti:
    """Remove the constant input of a composite (no offsets were used)."""
    if self.inputs and self.inputs[-1] == "1":
        return Lti(self.A, self.B[:, :-1], self.C, self.D[:, :-1], self.inputs[:-1],
                   self.outputs, self.x0, self.delays, self.sources)
    return self


Lti._drop_const = _drop_const  # type: ignore[attr-defined]


# One function per catalogue FMU, named by its record (orchestration.components.catalogue.Entry.reference):
# ``p`` is the FMU's parameter set (DEFAULTS updated with the component's parameters), the
# result its linear model with the FMU's port names.
def piezo_actuator(p: Mapping[str, float]) -> Lti:
    """PiezoActuator, eq. 22 with hysteresis off: ``M x'' + D x' + K x = T u``."""
    M, Dm, Kk, T = p["M"], p["D"], p["K"], p["T"]
    A = np.array([[0.0, 1.0], [-Kk / M, -Dm / M]])
    B = np.array([[0.0], [T / M]])
    C = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    return Lti(A, B, C, np.zeros((3, 1)), ["u"], ["x", "v", "F_h"],
               x0=np.array([p["x0"], p["v0"]]))


def hysteresis_compensator(p: Mapping[str, float]) -> Lti:
    """HysteresisCompensator without hysteresis: ``u_c = u``, ``x_model`` the linear model
    T/(M s^2 + D s + K) of ``u``, ``F_h_model = 0`` (the references are linear)."""
    M, Dm, Kk, T = p["M"], p["D"], p["K"], p["T"]
    A = np.array([[0.0, 1.0], [-Kk / M, -Dm / M]])
    B = np.array([[0.0], [T / M]])
    C = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    Dd = np.array([[1.0], [0.0], [0.0]])
    return Lti(A, B, C, Dd, ["u"], ["u_c", "x_model", "F_h_model"])


def sum_block(p: Mapping[str, float]) -> Lti:
    """Sum: ``y = k1 u1 + k2 u2 + k3 u3``."""
    return Lti.static([[p["k1"], p["k2"], p["k3"]]], ["u1", "u2", "u3"], ["y"])


def signal_source(p: Mapping[str, float]) -> Lti:
    """SignalSource: an exogenous input ``src`` (its values from :func:`signal_values`)."""
    blk = Lti.static([[1.0]], ["src"], ["y"])
    blk.sources = {"src": dict(p)}
    return blk


def transport_delay(p: Mapping[str, float]) -> Lti:
    """TransportDelay: ``y(t) = u(t - delay)``, cut into the output ``z`` and the input ``w``."""
    if p["delay"] == 0.0:
        return Lti.static([[1.0]], ["u"], ["y"])
    blk = Lti.static([[0.0, 1.0], [1.0, 0.0]], ["u", "w"], ["y", "z"])
    blk.delays = [("z", "w", float(p["delay"]), float(p["y_start"]))]
    return blk


def pid_controller(p: Mapping[str, float]) -> Lti:
    """PIDController without limits: ``u = (Kp + Ki/s + Kd s/(Tf s + 1))(r - y)``."""
    if p["u_min"] > -1e29 or p["u_max"] < 1e29:
        raise NotImplementedError("the linear reference has no output limits")
    return _error_controller(_pid_lti(p["Kp"], p["Ki"], p["Kd"], p["Tf"]))


def mimc_controller(p: Mapping[str, float]) -> Lti:
    """MIMCController: the PID form of eq. 8 / eq. 19 (:func:`mimc_gains_paper`)."""
    g = mimc_gains_paper(p["k"], p["tau_prod"], p["tau_sum"], p["alpha"], p["design_delay"])
    return _error_controller(_pid_lti(g["Kp"], g["Ki"], g["Kd"], p["Tf"], g["Kdd"]))


def imc_controller(p: Mapping[str, float]) -> Lti:
    """IMCController (Fig. 1): ``u = Q (r - y + y_m)``, ``Q = G^-1/(alpha s + 1)^n``; the
    internal model the inverted one or its own (``own_model``), delayed by ``model_delay``
    exactly (a delay cut, as the TransportDelay) or by python-control's Pade polynomials."""
    n = int(p["filter_order"])
    if n < 2:
        raise ValueError("filter_order < 2 makes Q = G^-1 G_f improper")
    k, a = p["k"], p["alpha"]
    den = np.poly1d([a, 1.0]) ** n
    Q = _tf_lti(np.array([p["tau_prod"], p["tau_sum"], 1.0]) / k, den.coeffs, "e", "u")
    km, tpm, tsm = ((p["k_model"], p["tau_prod_model"], p["tau_sum_model"])
                    if p["own_model"] else (k, p["tau_prod"], p["tau_sum"]))
    theta, order = float(p["model_delay"]), int(p["delay_model"])
    summ = Lti.static([[1.0, -1.0, 1.0]], ["r", "y", "ym_in"], ["e_sum"])
    Q = Lti(Q.A, Q.B, Q.C, Q.D, ["e_q"], ["u"])
    if theta > 0.0 and order == 0:
        Gm = _model_lti(km, tpm, tsm, "u_m", "z")
        wpass = Lti.static([[1.0]], ["w"], ["y_model"])  # y_model(t) = z(t - theta)
        blk = connect([summ, Q, Gm, wpass], [("e_sum", "e_q", 1.0), ("u", "u_m", 1.0),
                                             ("y_model", "ym_in", 1.0)],
                      ["r", "y", "w"], ["u", "y_model", "z"])._drop_const()
        blk.delays = [("z", "w", theta, 0.0)]
        return blk
    if theta > 0.0:
        Gm = _pade_model_lti(km, tpm, tsm, theta, order, "u_m", "y_model")
    else:
        Gm = _model_lti(km, tpm, tsm, "u_m", "y_model")
    return connect([summ, Q, Gm], [("e_sum", "e_q", 1.0), ("u", "u_m", 1.0),
                                  ("y_model", "ym_in", 1.0)],
                   ["r", "y"], ["u", "y_model"])._drop_const()


def smith_predictor_mimc(p: Mapping[str, float]) -> Lti:
    """SmithPredictorMIMC (Fig. 6c): ``u = C_M-IMC (r - y_pred)``,
    ``y_pred = y + yhat(t) - yhat(t - model_delay)``."""
    g = mimc_gains_paper(p["k"], p["tau_prod"], p["tau_sum"], p["alpha"], 0.0)
    Cp = _pid_lti(g["Kp"], g["Ki"], g["Kd"], p["Tf"], 0.0, "e_c", "u")
    Gm = _model_lti(p["k"], p["tau_prod"], p["tau_sum"], "u_m", "z")
    # y_pred = y + yhat - yhat_delayed ; e = r - y_pred
    pred = Lti.static([[1.0, 1.0, -1.0]], ["y", "yh_in", "w"], ["y_pred"])
    err = Lti.static([[1.0, -1.0]], ["r", "yp_in"], ["e"])
    blk = connect([pred, err, Cp, Gm],
                  [("z", "yh_in", 1.0), ("y_pred", "yp_in", 1.0), ("e", "e_c", 1.0),
                   ("u", "u_m", 1.0)], ["r", "y", "w"], ["u", "y_pred", "z"])._drop_const()
    theta = float(p["model_delay"])
    if theta == 0.0:  # yhat - yhat = 0: plain M-IMC on y
        return _error_controller(Cp)
    if int(p["delay_model"]) > 0:  # the delayed model as G times python-control's Pade
        Gp = _pade_model_lti(p["k"], p["tau_prod"], p["tau_sum"], theta,
                             int(p["delay_model"]), "u_p", "wp")
        return connect([pred, err, Cp, Gm, Gp],
                       [("z", "yh_in", 1.0), ("y_pred", "yp_in", 1.0), ("e", "e_c", 1.0),
                        ("u", "u_m", 1.0), ("u", "u_p", 1.0), ("wp", "w", 1.0)],
                       ["r", "y"], ["u", "y_pred"])._drop_const()
    blk.delays = [("z", "w", theta, 0.0)]
    return blk


def _block(model: str, params: Mapping[str, float]) -> Lti:
    """The linear model of one catalogue FMU with ports named as in the FMU: the function its
    catalogue record names, on :data:`DEFAULTS` updated with ``params``."""

    try:
        entry = catalogue.get(model)
        defaults = DEFAULTS[model]
    except KeyError:
        raise ValueError(f"no linear reference model for '{model}'") from None
    p = dict(defaults)
    p.update(params)
    return globals()[entry.reference](p)


# ====================================================================== signals
def _at_or_after(t: float, edge: float, side: str) -> bool:
    tol = 1e-9 * max(1.0, abs(edge))
    return t >= edge - tol if side == "right" else t > edge + tol


def signal_value(p: Mapping[str, float], t: float, side: str = "right") -> float:
    """A SignalSource's value at ``t`` (``side``: right or left limit), from the documented
    waveform definitions; the noise follows the documented rule of the catalogue (variance
    noise_power/sample_time, sample k drawn from ``numpy.random.default_rng([seed, k])``)."""
    w = int(p["waveform"])
    off, amp, t0 = p["offset"], p["amplitude"], p["start_time"]
    if w == 0:
        return off + amp
    if w == 1:
        return off + amp if _at_or_after(t, t0, side) else off
    if w == 2:
        on = _at_or_after(t, t0, side) and not _at_or_after(t, t0 + p["width"], side)
        return off + amp if on else off
    if w == 3:
        if not _at_or_after(t, t0, side):
            return off
        ts = p["sample_time"]
        k = (t - t0) / ts
        kk = int(math.floor(k + 1e-9)) if side == "right" else int(math.ceil(k - 1e-9)) - 1
        kk = max(kk, 0)
        n = float(np.random.default_rng([int(p["seed"]), kk]).standard_normal())
        return off + math.sqrt(p["noise_power"] / ts) * n
    if w == 4:
        if not _at_or_after(t, t0, side):
            return off
        return off + amp * math.sin(2 * math.pi * p["frequency"] * (t - t0) + p["phase"])
    raise ValueError(f"unknown waveform {w}")


def signal_values(p: Mapping[str, float], times, side: str = "right") -> np.ndarray:
    """:func:`signal_value` on an array of times (the same rules, evaluated with numpy: the
    reference needs every source on its whole grid, 10^5 points and more)."""
    t = np.asarray(times, dtype=float)
    w = int(p["waveform"])
    off, amp, t0 = p["offset"], p["amplitude"], p["start_time"]

    def after(edge: float) -> np.ndarray:
        tol = 1e-9 * max(1.0, abs(edge))
        return t >= edge - tol if side == "right" else t > edge + tol

    if w == 0:
        return np.full(t.shape, off + amp)
    if w == 1:
        return np.where(after(t0), off + amp, off)
    if w == 2:
        return np.where(after(t0) & ~after(t0 + p["width"]), off + amp, off)
    if w == 3:
        on = after(t0)
        out = np.full(t.shape, float(off))
        if not on.any():
            return out
        ts = p["sample_time"]
        k = (t[on] - t0) / ts
        kk = np.floor(k + 1e-9) if side == "right" else np.ceil(k - 1e-9) - 1
        kk = np.maximum(kk, 0).astype(np.int64)
        samples, index = np.unique(kk, return_inverse=True)
        draws = np.array([np.random.default_rng([int(p["seed"]), int(q)]).standard_normal()
                          for q in samples])
        out[on] = off + math.sqrt(p["noise_power"] / ts) * draws[index]
        return out
    if w == 4:
        wave = off + amp * np.sin(2 * math.pi * p["frequency"] * (t - t0) + p["phase"])
        return np.where(after(t0), wave, off)
    raise ValueError(f"unknown waveform {w}")


# ====================================================================== the diagram
def system_lti(system, record: Optional[Sequence[str]] = None) -> Lti:
    """The whole diagram of ``system`` as one :class:`Lti` (exogenous inputs: the sources'
    ``src`` and the delays' ``w``; outputs: every port of every block, named ``inst.var``)."""
    blocks = []
    ext = []
    for comp in system.components:
        blk = _block(comp.model, comp.parameters).prefixed(comp.name)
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
                p = dict(DEFAULTS["SignalSource"])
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
    # the same states to rounding (tests/test_references.py).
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


# ====================================================================== analysis helpers
def loop_at_delay(system, delay_instance: str = "delay"):
    """Frequency response helper: the loop cut at a TransportDelay.

    Returns ``(P, theta)`` where ``P(omega)`` is the complex gain from the delay's output ``w``
    to its input ``z`` with every source at zero, so that the loop gain is
    ``L(j omega) = -P(j omega) e^{-j omega theta}`` (negative-feedback convention).
    Only the named delay may be present (no other delay in the loop).
    """
    lti = system_lti(system)
    w = f"{delay_instance}.w"
    z = f"{delay_instance}.z"
    if len(lti.delays) != 1:
        raise ValueError("loop_at_delay needs exactly one delay in the diagram")
    j = lti.inputs.index(w)
    i = lti.outputs.index(z)
    theta = lti.delays[0][2]
    A, b, c, d = lti.A, lti.B[:, j], lti.C[i], lti.D[i, j]
    I = np.eye(lti.nx)

    def P(omega):
        # one batched solve of (j omega_k I - A) x_k = b for every frequency at once
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        M = 1j * omega[:, None, None] * I - A
        x = np.linalg.solve(M, np.broadcast_to(b.astype(complex), (omega.size, b.size))[..., None])
        return x[..., 0] @ c + d

    return P, theta


def delay_margin(system, delay_instance: str = "delay",
                 omegas: Optional[np.ndarray] = None) -> Dict[str, float]:
    """Gain crossover, phase margin [deg] and the largest delay the loop tolerates [s].

    Computed on the exact delay (``e^{-j omega theta}``), not on a Pade approximation:
    the delay margin is ``min over crossovers of (phase margin at theta=0)/omega_c``.
    """
    P, theta = loop_at_delay(system, delay_instance)
    if omegas is None:
        omegas = np.logspace(-4, 5, 20000)
    L0 = -P(omegas)
    mag = np.abs(L0)
    out = {"delay": theta, "crossover": math.nan, "phase_margin_deg": math.nan,
           "critical_delay": math.inf}
    idx = np.where(np.diff(np.sign(mag - 1.0)) != 0)[0]
    best = math.inf
    for i in idx:
        # refine by linear interpolation in log(omega)
        f = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        wc = math.exp(math.log(omegas[i]) + f * (math.log(omegas[i + 1]) - math.log(omegas[i])))
        ph0 = float(np.angle(-P(wc)[0]))  # phase of L at theta = 0, in (-pi, pi]
        pm0 = math.pi + ph0  # phase margin with no delay
        pm0 = pm0 % (2 * math.pi)
        crit = pm0 / wc
        if crit < best:
            best = crit
            pm = pm0 - wc * theta
            out.update(crossover=wc, phase_margin_deg=math.degrees(
                (pm + math.pi) % (2 * math.pi) - math.pi), critical_delay=crit)
    return out


def mimc_unit_step(t, alpha: float = 2.0, delay: float = 0.0) -> np.ndarray:
    """Analytic unit-step response of the ideal M-IMC loop, ``1 - exp(-(t-delay)/alpha)``."""
    t = np.asarray(t, float)
    return np.where(t >= delay, 1.0 - np.exp(-(t - delay) / alpha), 0.0)


def pade_delay_tf(theta: float, order: int = 10):
    """``e^{-theta s}`` as python-control's Pade approximation (for cross-checks)."""
    import control

    num, den = control.pade(theta, order)
    return control.tf(num, den)
