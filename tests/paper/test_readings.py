"""The paper's other readings as runs, the readings table, and the self-contained report.html.

References: every reading run against its monolithic reference (orchestration/paper/references.py,
python-control's Pade polynomials for the Pade predictor, exact delays otherwise), an analytic
final value (fig13: the IMC whose model carries the plant variation is open loop, u = G_INV r,
so y settles at k_plant/k_model_of_the_inverse = (1.1 T / 0.9 K)/(T/K) = 1.2222), and the paper's
printed numbers only as inputs of the table's tolerance logic.
"""
from __future__ import annotations

import base64
import json
import math
import re
import shutil
import subprocess
from html.parser import HTMLParser

import numpy as np
import pytest

from orchestration.paper.scenarios import readings as RD
from orchestration.paper import readings_table
from orchestration.tools import report_html, reproduce, runner
from orchestration.paper.scenarios import UNIT, get

LINEAR = {"plant.hysteresis": False}


def test_every_reading_is_a_run_after_the_main_runs():
    assert get("fig14").run_names[:2] == ["SP-MIMC", "IMC"]
    assert get("fig17").run_names[:4] == ["PID", "IMC", "MIMC", "SP-MIMC"]
    for r in RD.READINGS:
        names = get(r.scenario).run_names
        assert r.run in names and r.of in names
        assert names.index(r.run) > names.index(r.of)
        assert RD.is_reading(r.scenario, r.run) and not RD.is_reading(r.scenario, r.of)
    wanted = {("fig14", "SP-MIMC-pade"), ("fig15", "SP-MIMC-pade"), ("fig17", "SP-MIMC-pade"),
              ("fig17", "MIMC-eq8"), ("fig16", "MIMC-delay2.5"), ("fig16", "IMC-delay2.5"),
              ("fig13", "IMC-model-varied")}
    assert wanted <= {(r.scenario, r.run) for r in RD.READINGS}


def test_reading_runs_have_the_parameters_they_claim():
    def params(sid, run):
        return {f"{c.name}.{k}": v for c in get(sid).system(run).components
                for k, v in c.parameters.items()}

    for sid in ("fig14", "fig15", "fig17"):
        p = params(sid, "SP-MIMC-pade")
        assert p["controller.delay_model"] == 1
        assert p["controller.model_delay"] == p["delay.delay"]
        assert params(sid, "SP-MIMC").get("controller.delay_model", 0) == 0
    assert params("fig17", "MIMC-eq8").get("controller.design_delay", 0.0) == 0.0
    p = params("fig16", "MIMC-delay2.5")
    assert (p["delay.delay"], p["controller.design_delay"]) == (2.5, 2.0)
    p = params("fig13", "IMC-model-varied")
    assert p["controller.own_model"] is True
    assert p["controller.k_model"] == pytest.approx(p["plant.T"] / p["plant.K"], rel=1e-15)
    assert p.get("controller.k", 2.8186e-7) == 2.8186e-7  # the inverse stays nominal


#: the readings of issue 24 item 3, tested against python-control at reproduce's step and
#: algorithm in tests/paper/test_readings_text.py (at a plain 10 ms step the PI's proportional
#: kick, k Kp = 0.45, and the 1 ms derivative filter are resolved only by the refined step;
#: fig14 IMC-n1 is unstable by design)
_TEXT = {("fig14", "IMC-n1"), ("fig16", "MIMC-Tf1ms"), ("fig16", "MIMC-matched"),
         ("fig11", "PID-ZN"), ("fig17", "PID-ZN"), ("fig17", "PID-rivera-whole")}
_CHECKED_HERE = [r for r in RD.READINGS if (r.scenario, r.run) not in _TEXT]


@pytest.mark.parametrize("sid,run", [(r.scenario, r.run) for r in _CHECKED_HERE],
                         ids=[f"{r.scenario}-{r.run}" for r in _CHECKED_HERE])
def test_reading_run_matches_its_reference(fmu_dir, sid, run):
    """Co-simulated at 10 ms (reproduce's step), linear plant: within the 2 % band of the
    independent reference everywhere, and the same settling time to a step.  The eq. 19 M-IMC
    (design_delay > 0) is the exception the scenarios document (MIMC_DELAY_CHOICE): its
    second-derivative kick at the disturbance edge, held for a 10 ms step, is a transient of a
    few 0.1 um (the main fig16 MIMC run shows the same, 0.32 um)."""
    info = runner.run(sid, run, step=1e-2, overrides=LINEAR, fmu_dir=fmu_dir)
    m, ref = info.metrics, info.reference_metrics
    assert "error" not in ref
    eq19 = any(c.parameters.get("design_delay", 0.0) > 0 for c in get(sid).system(run).components)
    assert ref["max_abs_diff_units"] < (0.45 if eq19 else 0.02)
    assert m["stable"] and ref["stable"]
    if sid == "fig13":
        # y = (G_plant / G_nominal) G_f r: at t = 20 s, (1.1/0.9) (1 - (1 + 10) e^-10)
        expected = 1.1 / 0.9 * (1 - 11 * math.exp(-10.0))
        fv = m["windows"]["step"]["final_value"] / UNIT
        assert fv == pytest.approx(expected, rel=1e-3)
        assert ref["windows"]["step"]["final_value"] / UNIT == pytest.approx(expected, rel=1e-4)
    else:
        assert m["settling_time"] == pytest.approx(ref["settling_time"], abs=0.1)


def _fake(sid, **by_run):
    return {run: {"metrics": m} for run, m in by_run.items()}


def test_readings_rows_pick_the_closest_reading_and_apply_the_tolerance():
    results = {
        "fig15": _fake("fig15", **{"SP-MIMC": {"settling_time": 9.82, "overshoot": 0.0},
                                   "MIMC": {"settling_time": 8.73, "overshoot": 3.0},
                                   "SP-MIMC-pade": {"settling_time": 10.4, "overshoot": 1.0}}),
        "fig14": _fake("fig14", **{"SP-MIMC": {"settling_time": 32.8, "overshoot": 0.0,
                                               "stable": True},
                                   "IMC": {"settling_time": 60.0, "overshoot": 90.0,
                                           "stable": True},
                                   "SP-MIMC-pade": {"settling_time": 38.0, "overshoot": 12.0,
                                                    "stable": True}}),
    }
    rows = {(r["scenario"], r["paper_run"], r["quantity"]): r for r in readings_table.readings_rows(results)}
    r = rows[("fig15", "SP-MIMC", "settling_time")]        # paper 11 s
    assert r["closest"]["run"] == "SP-MIMC-pade" and r["follows"]  # 0.6 s < max(0.5, 1.1) s
    assert r["main"]["within"] is False                     # 1.18 s > 1.1 s
    r = rows[("fig15", "SP-MIMC", "overshoot")]             # paper "slight"
    assert r["closest"]["run"] == "SP-MIMC-pade" and r["follows"]
    r = rows[("fig15", "MIMC", "settling_time")]            # paper 16 s: no reading gives it
    assert r["candidates"] == ["MIMC"] and not r["follows"]
    r = rows[("fig14", "SP-MIMC", "settling_time")]         # 36.5 s, event at 20 s
    assert r["closest"]["run"] == "SP-MIMC-pade" and r["follows"]  # 1.5 s <= 1.65 s
    r = rows[("fig14", "IMC", "stable")]
    assert not r["follows"] and r["closest"]["how_close"] == "opposite verdict"
    text = "\n".join(readings_table.readings_table(list(rows.values())))
    assert "**no reading**" in text and "fig15 MIMC settling_time = 16" in text


def test_bad_band_is_rejected_by_name():
    with pytest.raises(ValueError, match="settling band = 2"):
        runner.measure(get("fig11"), np.arange(3.0), np.zeros(3), band=2)


def test_band_option_changes_the_settling_time(fmu_dir):
    """M-IMC of eq. 8 in fig11: e^{-(t-20)/alpha} leaves a band b at 20 + alpha ln(1/b)."""
    for band in (0.02, 0.05):
        info = runner.run("fig11", "MIMC", step=1e-2, stop=40.0, overrides=LINEAR,
                          fmu_dir=fmu_dir, band=band, with_reference=False)
        assert info.metrics["settling_time"] == pytest.approx(20 + 2 * math.log(1 / band),
                                                                 abs=0.2)


# ------------------------------------------------------------------ reproduce and report.html
class _Checker(HTMLParser):
    """Balanced non-void tags, and every reference the page makes (src, href) collected."""

    VOID = {"meta", "img", "br", "hr", "input", "link", "col", "area", "base", "source", "wbr"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.errors, self.srcs, self.hrefs, self.ids = [], [], [], [], set()
        self.tables = self.theads = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.srcs.append(a.get("src", ""))
        if tag == "a" and "href" in a:
            self.hrefs.append(a["href"])
        if tag in ("script", "link") and ("src" in a or "href" in a):
            self.errors.append(f"external resource {tag} {a}")
        self.tables += tag == "table"
        self.theads += tag == "thead"
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unbalanced </{tag}> (open: {self.stack[-3:]})")
            if tag in self.stack:
                while self.stack.pop() != tag:
                    pass
        else:
            self.stack.pop()


@pytest.fixture(scope="module")
def reproduced(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    reproduce.reproduce(out, workers=1, fmu_dir=fmu_dir, scenarios=["fig7", "fig12", "fig15"],
                     progress=False)
    return out


def test_reproduce_writes_the_readings(reproduced):
    metrics = json.loads((reproduced / "metrics.json").read_text())
    assert set(metrics) == {"fig7", "fig12", "fig15"}
    assert metrics["fig15"]["SP-MIMC-pade"]["reading"]["of"] == "SP-MIMC"
    assert "reading" not in metrics["fig15"]["SP-MIMC"]
    rows = json.loads((reproduced / "readings.json").read_text())
    assert {(r["scenario"], r["paper_run"], r["quantity"]) for r in rows} >= {
        ("fig15", "SP-MIMC", "settling_time"), ("fig15", "MIMC", "settling_time"),
        ("fig7", "open-loop", "first_peak_um")}
    md = (reproduced / "report.md").read_text()
    assert "## Readings" in md and "Reading `SP-MIMC-pade`" in md
    assert "8.2e-4" in md and "27 N/um" in md and "no visible effect" in md


def test_rivera_rule_on_the_delay_free_plant_has_no_derivative():
    """The report's correction: theta = 0 gives eq. 8's Kp and Ki (tau_sum/(k alpha),
    1/(k alpha)) but Kd = 0, not eq. 8's tau_prod/(k alpha) = 2.72."""
    from orchestration.paper.scenarios import PID_CHOICE, pid_rivera_fopdt

    k, ts, alpha = 2.8186e-7, 1.5951e-3, 2.0
    g = pid_rivera_fopdt(k, ts, 0.0, alpha)
    assert g["Kp"] == pytest.approx(ts / (k * alpha), rel=1e-12)
    assert g["Ki"] == pytest.approx(1 / (k * alpha), rel=1e-12)
    assert g["Kd"] == 0.0
    assert "Kd = 0" in PID_CHOICE.why and "exactly the M-IMC gains" not in PID_CHOICE.why


def test_report_html_is_valid_and_self_contained(reproduced):
    page = (reproduced / "report.html").read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    chk = _Checker()
    chk.feed(page)
    chk.close()
    assert chk.errors == [] and chk.stack == []
    md = (reproduced / "report.md").read_text()
    n_fig = len(re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md))
    assert n_fig == 3 and len(chk.srcs) == n_fig
    for src in chk.srcs:  # every figure embedded, and a real PNG
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    # every link stays inside the page, and every table is linked and has a header to sort by
    assert chk.hrefs and all(h.startswith("#") and h[1:] in chk.ids for h in chk.hrefs)
    assert chk.tables == chk.theads == md.count("\n|---")
    assert all(f"#table-{i}" in chk.hrefs for i in range(1, chk.tables + 1))
    try:
        import lxml.html
    except ImportError:  # lxml is not a dependency: the stdlib checks above are the test then
        return
    tree = lxml.html.fromstring(page)
    assert len(tree.findall(".//table")) == chk.tables
    assert tree.find(".//script") is not None


def test_report_html_names_a_missing_figure(tmp_path):
    (tmp_path / "report.md").write_text("# r\n\n![x](gone.png)\n\n| a | b |\n|---|---|\n| 1 | 2 |\n")
    page = report_html.write_html(tmp_path).read_text()
    assert 'alt="missing figure gone.png"' in page
    with pytest.raises(FileNotFoundError, match="no report"):
        report_html.write_html(tmp_path / "nothing")


def _browser():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_browser() is None, reason="no headless browser (chromium) installed; "
                                                "the HTML is still validated by the test above")
def test_report_html_in_a_headless_browser(reproduced, tmp_path):
    """The page loads in chromium, its script runs (it titles every table header) and it
    renders to a screenshot."""
    browser = _browser()
    page = reproduced / "report.html"
    common = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(common + ["--dump-dom", page.as_uri()], capture_output=True,
                         text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'title="click to sort"' in dom.stdout
    shot = tmp_path / "report.png"
    run = subprocess.run(common + ["--window-size=1200,1600", f"--screenshot={shot}",
                                   page.as_uri()], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20000


@pytest.mark.parametrize("delay_model", [0, 2], ids=["exact", "pade2"])
def test_imc_with_a_delayed_internal_model_matches_its_reference(fmu_dir, delay_model):
    """fig17's IMC with the loop's 1.5 s in its internal model (not a reading of the paper, a
    check of the FMU's and the reference's delay paths): co-simulation against the reference
    (exact delay cut, or control.pade of order 2)."""
    over = {**LINEAR, "controller.model_delay": 1.5, "controller.delay_model": delay_model}
    info = runner.run("fig17", "IMC", step=1e-2, overrides=over, fmu_dir=fmu_dir)
    ref = info.reference_metrics
    assert ref["max_abs_diff_units"] < 0.02
    assert info.metrics["settling_time"] == pytest.approx(ref["settling_time"], abs=0.1)
    if delay_model == 0:  # matched delayed model: the loop is G_f delayed, no overshoot
        assert ref["overshoot"] < 0.1
