"""Section 5.2, Fig. 12: band-limited white noise at the plant output."""
from __future__ import annotations

from typing import List, Tuple

from pza_fmu_src.core import paper

from orchestration.paper import diagrams as dg
from orchestration.paper.metrics import EventWindow, fmt
from orchestration.paper.scenario import Choice, Run, Scenario
from orchestration.paper.scenarios.common import (
    HYSTERESIS_CHOICE,
    IMC_CHOICE,
    UNIT,
    UNIT_CHOICE,
    _loop,
)


def scenario() -> Scenario:
    d = dg.noise(0.1 * UNIT ** 2, paper.NOISE_SAMPLE_TIME, paper.NOISE_SEED, 0.0)
    r = dg.constant(0.0)
    return Scenario(
        id="fig12", title="Band-limited white noise at the plant output (r = 0)",
        paper="section 5.2, Fig. 12", stop_time=40.0, step=1e-3,
        reproduce_step=0.01, spectrum_panel=True,
        runs=[Run("IMC", _loop("IMC", reference=r, disturbance=d)),
              Run("MIMC", _loop("MIMC", reference=r, disturbance=d))],
        windows=[EventWindow("noise", 0.0, 40.0, "noise", None, 0.0)], primary="noise",
        paper_numbers={"IMC": {"claim": "slower nullification"},
                       "MIMC": {"claim": "quicker nullification of the noise"}},
        paper_claim="M-IMC nullifies the band white noise more quickly than IMC (no number).",
        choices=[UNIT_CHOICE, IMC_CHOICE, HYSTERESIS_CHOICE,
                 Choice("noise", "Simulink's Band-Limited White Noise defaults scaled to 1 um: "
                        "noise power 0.1 um^2 s = 1e-13 m^2 s, sample time 0.1 s (paper), "
                        "seed 23341; variance = power/sample time, standard deviation 1 um",
                        "The paper names the block and its sample time only; the other "
                        "values are the block's defaults."),
                 Choice("metric", "RMS and IAE of y over [0, 40) s, and their ratio to the "
                        "noise's; no settling time for a stationary disturbance",
                        "'Quicker nullification' is a statement about the attenuation of the "
                        "disturbance; the sensitivity functions are S = alpha s/(alpha s+1) "
                        "(M-IMC) and 1 - 1/(alpha s+1)^2 (IMC, n = 2).")],
        quiet_from=0.0, growth_test=False, events=[], summary=_fig12_summary,
        explain=_fig12_explain)


def _fig12_summary(p, m, ref) -> Tuple[str, str, str]:
    return (str(p.get("claim", "-")),
            f"RMS {fmt((m.get('rms') or 0) / UNIT, '{:.3f}')} um, "
            f"IAE {fmt((m.get('iae') or 0) / UNIT, '{:.3f}')} um s",
            f"RMS {fmt((ref.get('rms') or 0) / UNIT, '{:.3f}')} um")


def _fig12_explain(m, facts) -> List[str]:
    return [
        f"- RMS of y: IMC {fmt((m['IMC'].get('rms') or 0) / UNIT, '{:.3f}')} um, M-IMC "
        f"{fmt((m['MIMC'].get('rms') or 0) / UNIT, '{:.3f}')} um for a 1 um-RMS noise.  "
        "The noise held for 0.1 s is mostly faster than either loop (alpha = 2 s), so "
        "both pass most of it; the slow part is attenuated about twice as well by the "
        "M-IMC, whose sensitivity alpha s/(alpha s + 1) is half of the IMC's "
        "(~2 alpha s) at low frequency.  The paper's 'quicker nullification' is "
        "reproduced as a lower RMS and IAE; the difference is small, and in the time plot "
        "both outputs lie on top of the noise.  The right panel of the figure shows it where "
        "it is: the attenuation |Y/D| (Welch spectra of the recorded y and d) against the "
        "sensitivities, M-IMC below IMC under 0.1 Hz."]


SCENARIO = scenario()
