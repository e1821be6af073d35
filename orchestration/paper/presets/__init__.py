r"""Named PiezoActuator parameter sets shipped with the package, and how they were made.

Issue 23 item 3 (current): ``realistic_actuator.json`` is PiezoActuator's steady Dahl law
(``hysteresis_law`` = 1) fitted by :func:`identify_steady_loop` (since issue 23 item 6 in
:mod:`orchestration.identification.loop`, with :func:`quasi_static_steady` and
:func:`hysteresis_width`, re-exported here) to the last of three 0-100 V
periods of a quasi-static Bouc-Wen stack (:data:`BOUC_WEN_STACK`, 30 um, 12.3 % loop), from
docs/hysteresis.md 8.2's law-1 loop scaled exactly to that stroke (x -> c x: T c, a1/c, a2/c^2,
b1/c, b0 unchanged); ``bouc_wen_stack.json`` is the Bouc-Wen stack itself (law 2, T = K d).
Both carry ``_meta.voltage_range`` (0-100 V, :func:`voltage_range`).
:func:`make_stack_presets` re-makes them.  What follows is the history: the law-0 recipe of
issue 14 (:func:`make_realistic`, :func:`identify_loop`), kept for its tests, whose preset
ratcheted.

``realistic_actuator.json``: a 30 um stack with about 12 % hysteresis in the Dahl model of eq.
22-25.  No published Dahl identification of a piezo stack in the paper's (second-order,
eq. 25) form is at hand, so the preset is *identified by this project from a synthetic
measured loop*, and says so in its ``_meta``:

1. The "measured" loop is made by a Bouc-Wen model, the standard rate-independent model of
   piezo-stack hysteresis (quasi-static, :func:`bouc_wen_loop`):
   :math:`x = d\,u - h`, :math:`dh = \alpha d\, du - \beta |du| h - \gamma du |h|`, with
   ``d`` = 0.35 um/V (30 um of travel over 0-100 V with the loop, Table 1) and ``alpha``, ``beta``, ``gamma`` chosen for a
   12 % loop width (:data:`BOUC_WEN`), driven from rest by two periods of
   :math:`u = 50 (1 - \cos 2\pi f t)` V.
2. The Dahl parameters ``T``, ``a1``, ``a2``, ``b1`` (``b0 = 0``, ``u_p = 30`` and ``M``, ``D``,
   ``K`` of eq. 31 kept) are fitted to that loop by :func:`scipy.optimize.least_squares` on
   the quasi-static response of eq. 22-25 (:func:`quasi_static_x`: ``K x + F_h = T u`` at each
   sample, the Dahl state advanced exactly in the x-domain), :func:`identify_loop`, on the
   second (steady) period with the mean removed: eq. 25 drifts by a constant ``F_h/K`` after
   the first rise (``p1`` tends to ``u_p/a2`` in both directions), which a recorded loop's
   arbitrary zero hides.
3. :func:`make_realistic` does both and writes the JSON; ``python -m orchestration.paper.presets``
   re-makes it and prints the fit.

What eq. 25 can and cannot do (found while making this preset).  Along a monotone piece the
x-domain law relaxes ``(p1, p2)`` towards its fixed point ``(u_p/a2, 0)`` *in both
directions*, and ``p1`` is the integral of ``p2`` over x.  Hence eq. 22-25 has no steady
hysteresis loop: with ``a2 > 0`` the loop of a repeated cycle fades as the state reaches the
fixed point (then ``F_h = b1 u_p/a2`` whatever the direction), and with small ``a2`` ``p1``
ratchets by about ``2 (u_p/a1)`` times the travel per cycle, so x creeps.  The fit keeps
``a2`` small and ``a1`` large (a Dahl length ``1/a1`` of 0.3 um): its 12 % opening is
mostly that creep within one period, a few um per period (``_meta.creep_per_period_m``), and
the creep goes on for thousands of periods (until ``b1 p1 -> b1 u_p/a2``): a ratchet, not a
loop.  That preset matched the measured width over the first periods from rest only; a
steady loop needs another reading of eq. 23-25, which law 1 is (docs/hysteresis.md 2 and 3).
``b1 < 0``: with the paper's sign (``b1 > 0``) eq. 25's first-period curve turns clockwise in
the (u, x) plane, against a stack's.

``plot_realistic_loop`` (``python -m orchestration.paper.presets --plot PNG``) draws the loops
of both shipped presets, x(u) and F_h(x) (docs/stack_loops.png).

Use: ``pza-cosim run SCENARIO --params <path of the JSON>`` or ``--preset realistic_actuator``;
from Python :func:`load` gives the parameters keyed by PiezoActuator names.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Dict, List, Mapping, Sequence, Tuple

import numpy as np

from orchestration.components.params import read_params
from orchestration.identification.loop import (hysteresis_width, identify_steady_loop,
                                              newton_in_bracket,
                                              quasi_static_steady)
from pza_fmu_src.core.plant import dahl_step
from pza_fmu_src.core.plant import PAPER_PARAMETERS
from pza_fmu_src.core.plant import PiezoPlant
from orchestration.util.output import atomic_path, atomic_write_text

__all__ = ["PRESET_DIR", "names", "path", "load", "voltage_range", "STACK_RANGE", "bouc_wen_loop", "quasi_static_x",
           "hysteresis_width", "identify_loop", "make_realistic", "BOUC_WEN", "drive",
           "BOUC_WEN_STACK", "quasi_static_steady", "identify_steady_loop", "make_stack_presets",
           "plot_realistic_loop"]

PRESET_DIR = Path(__file__).resolve().parent

#: the synthetic measured stack: d [m/V], alpha [1], beta [1/V], gamma [1/V]
BOUC_WEN = {"d": 0.35e-6, "alpha": 0.30, "beta": 0.03, "gamma": 0.01}


def names() -> List[str]:
    """The preset names (JSON files in this folder)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def path(name: str) -> Path:
    """The JSON file of the preset ``name``; ``KeyError`` naming the known ones."""
    p = PRESET_DIR / f"{name}.json"
    if not p.is_file():
        raise KeyError(f"unknown preset {name!r}; the presets are {', '.join(names())}")
    return p


def load(name: str) -> Dict[str, float]:
    """The PiezoActuator parameters of preset ``name`` (its ``_meta`` left out)."""
    return read_params(path(name))


#: the stack's voltage range [V] (Table 1: 0-100 V) when a preset states none
STACK_RANGE = (0.0, 100.0)


def voltage_range(name: str) -> Tuple[float, float]:
    """``(u_min, u_max)`` [V] the stack of preset ``name`` may be driven with: its
    ``_meta.voltage_range``, or :data:`STACK_RANGE`."""
    with open(path(name)) as f:
        meta = json.load(f).get("_meta", {})
    lo, hi = meta.get("voltage_range", STACK_RANGE)
    return float(lo), float(hi)


def drive(periods: int = 2, samples: int = 1000, vpp: float = 100.0) -> np.ndarray:
    """``u = vpp/2 (1 - cos 2 pi r)`` at ``samples`` points per period, from rest."""
    r = np.arange(periods * samples + 1) / samples
    return 0.5 * vpp * (1.0 - np.cos(2.0 * np.pi * r))


def bouc_wen_loop(u: Sequence[float], d: float, alpha: float, beta: float,
                  gamma: float) -> np.ndarray:
    """Quasi-static Bouc-Wen displacement for the voltage samples ``u`` (from h = 0).

    Integrated in the voltage domain (rate independent) with 20 sub-steps per sample (RK2)."""
    u = np.asarray(u, dtype=float)
    h = 0.0
    x = np.empty_like(u)
    x[0] = d * u[0]

    def dh(h, du):
        return alpha * d * du - beta * abs(du) * h - gamma * du * abs(h)

    for k in range(1, len(u)):
        du = (u[k] - u[k - 1]) / 20.0
        for _ in range(20):
            k1 = dh(h, du)
            h += dh(h + 0.5 * k1, du)
        x[k] = d * u[k] - h
    return x


def quasi_static_x(u: Sequence[float], params: Mapping[str, float]) -> np.ndarray:
    """The rest position of eq. 22-25 for each voltage sample: ``K x + F_h(x) = T u``.

    ``b0 = 0`` only.  Between samples the motion is monotone; the Dahl state is advanced
    exactly along it (the core's x-domain law) and x found by Newton's method on the branch
    (``dF_h/dx = b1 p2``), bracketed by bisection."""

    K, T = params["K"], params["T"]
    a1, a2, b1, up = params["a1"], params["a2"], params["b1"], params["u_p"]
    if params.get("b0", 0.0):
        raise ValueError("quasi_static_x: b0 != 0 is not supported (stick-slip)")
    rho = a1 + math.sqrt(a2)
    x, p1, p2 = 0.0, 0.0, 0.0
    out = np.empty(len(u))
    for k, uk in enumerate(np.asarray(u, dtype=float)):
        target = T * uk

        def g(xn):
            q1, q2 = dahl_step(p1, p2, xn - x, a1, a2, up, rho)
            return K * xn + b1 * q1 - target, K + b1 * q2, q1, q2

        r0 = K * x + b1 * p1 - target
        if r0 == 0.0:
            out[k] = x
            continue
        # the motion goes against the residual; bracket [lo, hi] on that side
        step = -r0 / K
        lo, hi = (x, x + 2 * step) if step > 0 else (x + 2 * step, x)
        for _ in range(60):
            if (g(hi)[0] > 0) if step > 0 else (g(lo)[0] < 0):
                break
            if step > 0:
                hi += 2 * (hi - lo)
            else:
                lo -= 2 * (hi - lo)
        xn = newton_in_bracket(g, x + step, lo, hi, rtol=1e-15, floor=1e-12, max_iter=60,
                               closed=False)
        q1, q2 = dahl_step(p1, p2, xn - x, a1, a2, up, rho)
        x, p1, p2 = xn, q1, q2
        out[k] = x
    return out


def identify_loop(u: Sequence[float], x: Sequence[float], base: Mapping[str, float],
                  starts: Sequence[Mapping[str, float]], fit_from: int = 0) -> Dict[str, object]:
    """Fit ``T``, ``a1``, ``a2``, ``b1`` of eq. 22-25 to a quasi-static loop ``x(u)``.

    ``base``: the other parameters (M, D, K, u_p; b0 = 0); ``starts``: initial guesses (the
    best fit of all is kept: the problem has local minima).  The model is driven by all of
    ``u`` from rest; the residual is taken from sample ``fit_from`` on (the steady loop) with
    its mean removed, since a recorded loop has an arbitrary zero, plus the difference of the
    loop widths (:func:`hysteresis_width`) weighted like all samples together: the shape of
    eq. 25's loop differs from a stack's, and without it the fit trades width for shape.
    Log-parameters within a
    factor 30 of each start, :func:`scipy.optimize.least_squares`.  Returns the parameters,
    the RMS and largest residual relative to the peak-to-peak of x, the offset, and the
    optimizer's message."""
    from scipy.optimize import least_squares

    names_ = ("T", "a1", "a2", "b1")
    x = np.asarray(x, dtype=float)
    scale = np.ptp(x[fit_from:])

    sign = {"b1": 1.0}

    def params(z):
        p = dict(base)
        p.update({n: float(math.exp(v)) for n, v in zip(names_, z)})
        p["b1"] *= sign["b1"]
        p["b0"] = 0.0
        return p

    width = hysteresis_width(u[fit_from:], x[fit_from:])
    n_w = math.sqrt(len(x) - fit_from)  # the width counts like every sample together

    def residual(z):
        xm = quasi_static_x(u, params(z))
        r = (xm[fit_from:] - x[fit_from:]) / scale
        w = hysteresis_width(u[fit_from:], xm[fit_from:]) - width
        return np.append(r - r.mean(), n_w * w)

    best, best_sign = None, 1.0
    for start in starts:
        sign["b1"] = math.copysign(1.0, start["b1"])
        z0 = np.log([abs(start[n]) for n in names_])
        sol = least_squares(residual, z0, bounds=(z0 - math.log(30.0), z0 + math.log(30.0)),
                            x_scale=1.0, diff_step=1e-6, max_nfev=40)
        if best is None or sol.cost < best.cost:
            best, best_sign = sol, sign["b1"]
    sign["b1"] = best_sign
    p = params(best.x)
    offset = float(np.mean(quasi_static_x(u, p)[fit_from:] - x[fit_from:]))
    shape = best.fun[:-1]
    return {"parameters": p, "rms_residual": float(np.sqrt(np.mean(shape ** 2))),
            "max_residual": float(np.max(np.abs(shape))), "offset_m": offset,
            "message": best.message, "nfev": int(best.nfev)}


def make_realistic(write: bool = True) -> Dict[str, object]:
    """The recipe of ``realistic_actuator.json`` (module docstring); writes it if ``write``."""

    u = drive(2, 200)
    x_meas = bouc_wen_loop(u, **BOUC_WEN)
    base = {k: PAPER_PARAMETERS[k] for k in ("M", "D", "K", "u_p")}
    # starts: Dahl lengths 1/a1, 1/sqrt(a2) of the order of the travel x_s, F_h ~ 0.3 K x_s
    K, up = base["K"], base["u_p"]
    xs = 100.0 * PAPER_PARAMETERS["T"] / K
    starts = []
    # b1 < 0 turns eq. 25's loop the way a piezo stack's turns (see the module docstring)
    for a1x, a2x, beta in ((2.0, 1.0, -0.3), (3.0, 0.5, -0.3), (4.0, 2.0, -0.3),
                           (2.0, 1.0, 0.3)):
        b1 = beta * K * xs / (up * xs * xs / (2.0 + a2x ** 2))
        starts.append({"T": PAPER_PARAMETERS["T"] * (0.8 if beta < 0 else 1.2),
                       "a1": a1x / xs, "a2": (a2x / xs) ** 2, "b1": b1})
    fit = identify_loop(u, x_meas, base, starts, fit_from=len(u) // 2)
    p = fit["parameters"]
    last = slice(len(u) // 2, None)
    x_fit = quasi_static_x(u, p)
    result = {
        "parameters": p, "fit": {k: v for k, v in fit.items() if k != "parameters"},
        "measured_width": hysteresis_width(u[last], x_meas[last]),
        "fitted_width": hysteresis_width(u[last], x_fit[last]),
        "measured_ptp_um": float(np.ptp(x_meas[last]) * 1e6),
        "fitted_ptp_um": float(np.ptp(x_fit[last]) * 1e6),
    }
    ten = quasi_static_x(drive(10, 100), p)
    result["creep_per_period_m"] = float((ten[-101:].min() - ten[100:201].min()) / 9.0)
    if write:
        meta = {
            "what": "a 30 um piezo stack with about 12 % hysteresis in the Dahl model of "
                    "eq. 22-25 (M, D, K of eq. 31 kept; b0 = 0; u_p = 30)",
            "source": "identified by pza-cosim (orchestration.paper.presets.identify_loop) from a "
                      "synthetic measured loop: a quasi-static Bouc-Wen stack "
                      f"(d = {BOUC_WEN['d']:g} m/V, alpha = {BOUC_WEN['alpha']:g}, beta = "
                      f"{BOUC_WEN['beta']:g} 1/V, gamma = {BOUC_WEN['gamma']:g} 1/V) driven "
                      "from rest by two periods of u = 50 (1 - cos 2 pi f t) V; not a "
                      "measurement of a real actuator",
            "fit_rms_residual": result["fit"]["rms_residual"],
            "fit_offset_m": result["fit"]["offset_m"],
            "creep_per_period_m": result["creep_per_period_m"],
            "caveat": "eq. 25 has no steady loop: this preset's x creeps by creep_per_period_m "
                      "per 0-100 V period (p1 ratchets towards u_p/a2); realistic for the "
                      "first periods from rest (orchestration/paper/presets/__init__.py)",
            "measured_width": result["measured_width"], "fitted_width": result["fitted_width"],
            "remake": "python -m orchestration.paper.presets",
        }
        data = {"_meta": meta}
        data.update({k: p[k] for k in ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")})
        atomic_write_text(PRESET_DIR / "realistic_actuator.json", json.dumps(data, indent=2) + "\n")
    return result


#: the synthetic measured stack of issue 23 (item 3): Bouc-Wen, 0.35 um/V (the existing
#: BOUC_WEN loop, about 30 um of travel over 0-100 V with a 12 % loop)
BOUC_WEN_STACK = dict(BOUC_WEN)

#: start of the steady-Dahl fit: docs/hysteresis.md 8.2's set (a1 = 1e6, a2 = 1e11, b1 = 1.5e9,
#: b0 = 1.5e3, 21.8 um, 12.6 %) scaled exactly to 30 um (x -> c x: T c, a1/c, a2/c^2, b1/c, b0)
_STEADY_START = {"a1": 1e6, "a2": 1e11, "b1": 1.5e9, "b0": 1.5e3, "stroke_m": 21.84e-6}


def make_stack_presets(write: bool = True, samples: int = 100,
                       max_nfev: int = 8) -> Dict[str, object]:
    """The recipe of ``realistic_actuator.json`` (law 1, steady Dahl, fitted) and
    ``bouc_wen_stack.json`` (law 2, the "measured" stack itself), issue 23 item 3.

    1. The measured stack: Bouc-Wen with :data:`BOUC_WEN_STACK` (quasi-static, the voltage
       domain), three periods of 0-100 V from rest; the last period is the loop.
    2. Law 1 fitted to it by :func:`identify_steady_loop` (M, D, K, u_p of the paper kept),
       from docs/hysteresis.md 8.2's loop scaled to the measured stroke.
    The Bouc-Wen preset is PiezoActuator's law 2 with the same d, alpha, beta, gamma and
    T = K d (its rest position is then x = d u - h, the measured loop).
    """
    u = drive(3, samples)
    last = slice(2 * samples, None)
    x_meas = bouc_wen_loop(u, **BOUC_WEN_STACK)
    base = {k: PAPER_PARAMETERS[k] for k in ("M", "D", "K", "u_p")}
    c = float(np.ptp(x_meas[last])) / _STEADY_START["stroke_m"]
    st = _STEADY_START
    start = {"T": PAPER_PARAMETERS["T"] * c, "a1": st["a1"] / c, "a2": st["a2"] / c ** 2,
             "b1": st["b1"] / c, "b0": st["b0"]}
    fit = identify_steady_loop(u, x_meas, base, start, fit_from=last.start, max_nfev=max_nfev)
    p = fit["parameters"]
    x_fit = quasi_static_steady(u, p)
    result = {"parameters": p, "fit": {k: v for k, v in fit.items() if k != "parameters"},
              "measured_width": hysteresis_width(u[last], x_meas[last]),
              "fitted_width": hysteresis_width(u[last], x_fit[last]),
              "measured_ptp_um": float(np.ptp(x_meas[last]) * 1e6),
              "fitted_ptp_um": float(np.ptp(x_fit[last]) * 1e6)}
    bw = BOUC_WEN_STACK
    src = (f"a synthetic measured loop: a quasi-static Bouc-Wen stack (x = d u - h, dh = alpha d du - beta |du| h - gamma "
           f"du |h|; d = {bw['d']:g} m/V, alpha = {bw['alpha']:g}, beta = {bw['beta']:g} 1/V, "
           f"gamma = {bw['gamma']:g} 1/V: the standard piezo-stack model, parameters chosen by "
           "pza-cosim for a 30 um stack with a 12 % loop over 0-100 V); not a measurement of a "
           "real actuator")
    if write:
        meta = {
            "what": "a 30 um piezo stack with a steady, counter-clockwise 12 % hysteresis loop: "
                    "PiezoActuator's steady Dahl law (hysteresis_law = 1), M, D, K, u_p of "
                    "eq. 31 kept",
            "source": "identified by pza-cosim (orchestration.paper.presets."
                      "identify_steady_loop) from the last of three periods of 0-100 V of "
                      + src,
            "fit_rms_residual": result["fit"]["rms_residual"],
            "fit_max_residual": result["fit"]["max_residual"],
            "fit_start": "docs/hysteresis.md 8.2's law-1 loop (a1 = 1e6, a2 = 1e11, b1 = 1.5e9, "
                         "b0 = 1.5e3) scaled exactly to the measured stroke",
            "fit_evaluations": result["fit"]["nfev"],
            "fit_message": result["fit"]["message"],
            "measured_width": result["measured_width"],
            "fitted_width": result["fitted_width"],
            "voltage_range": list(STACK_RANGE),
            "remake": "python -m orchestration.paper.presets",
        }
        data: Dict[str, object] = {"_meta": meta}
        data.update({k: p[k] for k in ("M", "D", "K", "T", "a1", "a2", "b1", "b0", "u_p")})
        data["hysteresis_law"] = 1
        atomic_write_text(PRESET_DIR / "realistic_actuator.json", json.dumps(data, indent=2) + "\n")
        K = PAPER_PARAMETERS["K"]
        bw_meta = {"what": "the synthetic measured stack itself: PiezoActuator's Bouc-Wen law "
                           "(hysteresis_law = 2), T = K bw_d so that the rest position is "
                           "x = d u - h; M, D, K of eq. 31",
                   "source": src, "voltage_range": list(STACK_RANGE),
                   "remake": "python -m orchestration.paper.presets"}
        bdata: Dict[str, object] = {"_meta": bw_meta}
        bdata.update({k: PAPER_PARAMETERS[k] for k in ("M", "D", "K")})
        bdata.update({"T": K * bw["d"], "bw_d": bw["d"], "bw_alpha": bw["alpha"],
                      "bw_beta": bw["beta"], "bw_gamma": bw["gamma"], "hysteresis_law": 2})
        atomic_write_text(PRESET_DIR / "bouc_wen_stack.json", json.dumps(bdata, indent=2) + "\n")
    return result


def _core_loop(params: Mapping[str, float], f: float = 1.0, periods: int = 3,
               n: int = 1000) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u, x, F_h of the PiezoActuator core under ``u = 50 (1 - cos 2 pi f t)`` V from rest
    (first-order hold, ``n`` steps a period), last period."""
    p = dict(params)
    law = int(p.pop("hysteresis_law", 0))
    plant = PiezoPlant(hysteresis_law=law, **p)
    h = 1.0 / (f * n)
    u = 50.0 * (1.0 - np.cos(2.0 * np.pi * np.arange(periods * n + 1) / n))
    x, fh = [plant.x], [0.0]
    for k in range(periods * n):
        plant.step(float(u[k]), h, (u[k + 1] - u[k]) / h)
        x.append(plant.x)
        fh.append(plant.F_h)
    last = slice((periods - 1) * n, None)
    return u[last], np.array(x)[last], np.array(fh)[last]


def plot_realistic_loop(out: Path) -> Path:
    """The loops of both stack presets (``docs/stack_loops.png``): x(u) and F_h(x) of the
    last of three 0-100 V periods from rest.  Quasi-static curves from this module's own
    integrations (the Bouc-Wen stack in the voltage domain, :func:`bouc_wen_loop`; law 1 by
    :func:`quasi_static_steady`; at rest ``F_h = T u - K x``), and the PiezoActuator core on a
    1 Hz sine (its ``F_h`` output), so that the figure also checks the core against them."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u = drive(3, 200)
    last = slice(2 * 200, None)
    bw = load("bouc_wen_stack")
    st = load("realistic_actuator")
    x_bw = bouc_wen_loop(u, **BOUC_WEN_STACK)
    x_st = quasi_static_steady(u, st)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.8), dpi=110)
    curves = [("bouc_wen_stack (law 2), quasi-static", u[last], x_bw[last],
               bw["T"] * u[last] - bw["K"] * x_bw[last], dict(lw=2.4, color="0.65")),
              ("realistic_actuator (law 1), quasi-static", u[last], x_st[last],
               st["T"] * u[last] - st["K"] * x_st[last], dict(lw=1.3, ls="--", color="C0"))]
    for name, params, color in (("bouc_wen_stack", bw, "C3"), ("realistic_actuator", st, "C2")):
        uc, xc, fc = _core_loop(params)
        curves.append((f"{name}, PiezoActuator core, 1 Hz", uc, xc, fc,
                       dict(lw=1.0, ls=":", color=color)))
    for name, uu, xx, ff, style in curves:
        w = hysteresis_width(uu, xx)
        ax1.plot(uu, xx * 1e6, label=f"{name}: width {w:.1%}", **style)
        ax2.plot(xx * 1e6, ff, label=name, **style)
    ax1.set_xlabel("voltage u [V]")
    ax1.set_ylabel("displacement x [um]")
    ax1.set_title("x(u), last of three 0-100 V periods from rest", fontsize=10)
    ax2.set_xlabel("displacement x [um]")
    ax2.set_ylabel("hysteresis force F_h [N] (law 1: b1 P1 + b0 P2; law 2: K h)")
    ax2.set_title("F_h(x): the force that opens the loop", fontsize=10)
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=6.5, loc="upper left")
    fig.suptitle("the stack presets: counter-clockwise, closed, rate independent", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out
