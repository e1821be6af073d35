"""The paper's linear models, one per catalogue FMU, each registered with its parameter
defaults beside its equations."""
from __future__ import annotations

import math
from typing import Callable, Dict, Mapping, Tuple

import numpy as np

from orchestration.components import catalogue
from orchestration.paper.references.lti import Lti, connect, parallel, tf_lti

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
        terms.append(tf_lti([Ki], [1.0, 0.0], inp, out))
    if Kd:
        terms.append(tf_lti([Kd / Tf, 0.0], [1.0, 1.0 / Tf], inp, out))
    if Kdd:
        terms.append(tf_lti([Kdd / Tf ** 2, 0.0, 0.0], [1.0, 2.0 / Tf, 1.0 / Tf ** 2], inp, out))
    return parallel(terms, inp, out)


def _model_lti(k, tau_prod, tau_sum, inp="u", out="y") -> Lti:
    """``k/(tau_p s^2 + tau_s s + 1)`` in the physical states (y, y')."""
    if tau_prod == 0.0:
        return tf_lti([k], [tau_sum, 1.0], inp, out)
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
    return tf_lti(np.polymul([k], num), np.polymul([tau_prod, tau_sum, 1.0], den), inp, out)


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



# ---------------------------------------------------------------------- the models, registered
#: model name -> (its linear model, its parameter defaults), filled by :func:`model`
MODELS: Dict[str, Tuple[Callable[[Mapping[str, float]], Lti], Dict[str, float]]] = {}


def model(name: str, **defaults):
    """Register the decorated function as the linear model of the catalogue FMU ``name``, with
    the FMU's parameter defaults (typed from the paper, not imported from the FMU sources;
    tests/fmus/test_catalogue.py compares them with the built FMUs). The function takes the
    parameter set (the defaults updated with a component's parameters) and returns the FMU's
    linear model with its port names."""
    def register(fn):
        if name in MODELS:
            raise ValueError(f"two reference models for {name!r}: {MODELS[name][0].__name__} "
                             f"and {fn.__name__}")
        MODELS[name] = (fn, dict(defaults))
        return fn
    return register

@model("PiezoActuator", M=0.1828, D=190.154, K=119206.85, T=0.0336, x0=0.0, v0=0.0, hysteresis=True)
def piezo_actuator(p: Mapping[str, float]) -> Lti:
    """PiezoActuator, eq. 22 with hysteresis off: ``M x'' + D x' + K x = T u``."""
    M, Dm, Kk, T = p["M"], p["D"], p["K"], p["T"]
    A = np.array([[0.0, 1.0], [-Kk / M, -Dm / M]])
    B = np.array([[0.0], [T / M]])
    C = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    return Lti(A, B, C, np.zeros((3, 1)), ["u"], ["x", "v", "F_h"],
               x0=np.array([p["x0"], p["v0"]]))


@model("HysteresisCompensator", M=0.1828, D=190.154, K=119206.85, T=0.0336)
def hysteresis_compensator(p: Mapping[str, float]) -> Lti:
    """HysteresisCompensator without hysteresis: ``u_c = u``, ``x_model`` the linear model
    T/(M s^2 + D s + K) of ``u``, ``F_h_model = 0`` (the references are linear)."""
    M, Dm, Kk, T = p["M"], p["D"], p["K"], p["T"]
    A = np.array([[0.0, 1.0], [-Kk / M, -Dm / M]])
    B = np.array([[0.0], [T / M]])
    C = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    Dd = np.array([[1.0], [0.0], [0.0]])
    return Lti(A, B, C, Dd, ["u"], ["u_c", "x_model", "F_h_model"])


@model("Sum", k1=1.0, k2=1.0, k3=0.0)
def sum_block(p: Mapping[str, float]) -> Lti:
    """Sum: ``y = k1 u1 + k2 u2 + k3 u3``."""
    return Lti.static([[p["k1"], p["k2"], p["k3"]]], ["u1", "u2", "u3"], ["y"])


@model("SignalSource", waveform=1, amplitude=1.0, offset=0.0, start_time=0.0, width=1.0,
       frequency=1.0, phase=0.0, noise_power=0.1, sample_time=0.1, seed=23341)
def signal_source(p: Mapping[str, float]) -> Lti:
    """SignalSource: an exogenous input ``src`` (its values from :func:`signal_values`)."""
    blk = Lti.static([[1.0]], ["src"], ["y"])
    blk.sources = {"src": dict(p)}
    return blk


@model("TransportDelay", delay=0.0, y_start=0.0)
def transport_delay(p: Mapping[str, float]) -> Lti:
    """TransportDelay: ``y(t) = u(t - delay)``, cut into the output ``z`` and the input ``w``."""
    if p["delay"] == 0.0:
        return Lti.static([[1.0]], ["u"], ["y"])
    blk = Lti.static([[0.0, 1.0], [1.0, 0.0]], ["u", "w"], ["y", "z"])
    blk.delays = [("z", "w", float(p["delay"]), float(p["y_start"]))]
    return blk


@model("PIDController", Kp=0.0, Ki=0.0, Kd=0.0, Tf=1e-4, u_min=-1e30, u_max=1e30)
def pid_controller(p: Mapping[str, float]) -> Lti:
    """PIDController without limits: ``u = (Kp + Ki/s + Kd s/(Tf s + 1))(r - y)``."""
    if p["u_min"] > -1e29 or p["u_max"] < 1e29:
        raise NotImplementedError("the linear reference has no output limits")
    return _error_controller(_pid_lti(p["Kp"], p["Ki"], p["Kd"], p["Tf"]))


@model("MIMCController", k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
       design_delay=0.0, Tf=1e-4,
       u_min=-1e30, u_max=1e30)
def mimc_controller(p: Mapping[str, float]) -> Lti:
    """MIMCController: the PID form of eq. 8 / eq. 19 (:func:`mimc_gains_paper`)."""
    if p["u_min"] > -1e29 or p["u_max"] < 1e29:
        raise NotImplementedError("the linear reference has no output limits")
    g = mimc_gains_paper(p["k"], p["tau_prod"], p["tau_sum"], p["alpha"], p["design_delay"])
    return _error_controller(_pid_lti(g["Kp"], g["Ki"], g["Kd"], p["Tf"], g["Kdd"]))


@model("IMCController", k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
       filter_order=2, own_model=False, k_model=2.8186e-7, tau_prod_model=1.5334e-6,
       tau_sum_model=1.5951e-3, model_delay=0.0, delay_model=0,
       u_min=-1e30, u_max=1e30)
def imc_controller(p: Mapping[str, float]) -> Lti:
    """IMCController (Fig. 1): ``u = Q (r - y + y_m)``, ``Q = G^-1/(alpha s + 1)^n``; the
    internal model the inverted one or its own (``own_model``), delayed by ``model_delay``
    exactly (a delay cut, as the TransportDelay) or by python-control's Pade polynomials."""
    if p["u_min"] > -1e29 or p["u_max"] < 1e29:
        raise NotImplementedError("the linear reference has no output limits")
    n = int(p["filter_order"])
    if n < 2:
        raise ValueError("filter_order < 2 makes Q = G^-1 G_f improper")
    k, a = p["k"], p["alpha"]
    den = np.poly1d([a, 1.0]) ** n
    Q = tf_lti(np.array([p["tau_prod"], p["tau_sum"], 1.0]) / k, den.coeffs, "e", "u")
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


@model("SmithPredictorMIMC", k=2.8186e-7, tau_prod=1.5334e-6, tau_sum=1.5951e-3, alpha=2.0,
       model_delay=0.0, Tf=1e-4, delay_model=0,
       u_min=-1e30, u_max=1e30)
def smith_predictor_mimc(p: Mapping[str, float]) -> Lti:
    """SmithPredictorMIMC (Fig. 6c): ``u = C_M-IMC (r - y_pred)``,
    ``y_pred = y + yhat(t) - yhat(t - model_delay)``."""
    if p["u_min"] > -1e29 or p["u_max"] < 1e29:
        raise NotImplementedError("the linear reference has no output limits")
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


def block(model_name: str, params: Mapping[str, float]) -> Lti:
    """The linear model of one catalogue FMU with ports named as in the FMU, on its defaults
    updated with ``params``."""
    try:
        fn, defaults = MODELS[model_name]
    except KeyError:
        raise ValueError(f"no linear reference model for '{model_name}'") from None
    return fn({**defaults, **params})


#: every model's parameter defaults, by model name
DEFAULTS: Dict[str, Dict[str, float]] = {name: d for name, (_, d) in MODELS.items()}
#: the signal source's defaults, which the solver completes a source's parameters with
SOURCE_DEFAULTS = DEFAULTS["SignalSource"]


def _check_against_the_catalogue() -> None:
    """At import: one model per catalogue FMU, the function its record names."""
    names = set(catalogue.CATALOGUE)
    if set(MODELS) != names:
        raise ImportError(f"reference models {sorted(MODELS)} != catalogue {sorted(names)}")
    for name, (fn, _) in MODELS.items():
        if catalogue.get(name).reference != fn.__name__:
            raise ImportError(f"catalogue record {name} names the reference "
                              f"{catalogue.get(name).reference!r}, registered: {fn.__name__}")


_check_against_the_catalogue()
