"""pytest plugin of pza-cosim: co-simulation tests in a user's own test suite.

Registered as the ``pytest11`` entry point ``pza_cosim`` (pyproject.toml), so that pytest loads
it wherever pza-cosim is installed.  It gives

* ``pza_fmu_dir`` (session): the folder of the FMUs, built once per session (into a temporary
  folder, or into ``--pza-fmu-dir DIR`` / ``$PZA_FMU_DIR`` where only the missing ones are
  built);
* ``pza_run`` (session): ``pza_run("fig11", "MIMC", set={...}, step=0.01)`` or
  ``pza_run(ssp="loop.ssp")`` co-simulates a system once per session and returns a
  :class:`SystemRun` (its signals, metrics, verdict and, on demand, its monolithic reference);
* ``pza_check`` (function): the assertion helpers bound to the test, so that a failure's plot
  is named after it: ``pza_check.metric(run, "settling_time", max=28.5)``,
  ``pza_check.signal(run, "plant.x", abs_max=1e-6, window=(20, 40))``,
  ``pza_check.tracks(run, "expected.csv", tolerance=1e-8)``,
  ``pza_check.order([run_a, run_b], "settling_time")``.

A failed helper raises ``AssertionError`` with the metric, the measured value, the bound, what
the same assertion gives on the monolithic reference (coupling error or regression) and the
path of a PNG written beside the test report (the folder of ``--junitxml``, else
``--pza-plots DIR``, else ``pza-plots/`` under pytest's root).  The same helpers are
importable as functions (:func:`assert_metric`, ...).  The spec semantics are those of
``pza-cosim check`` (docs/check.md).
"""
from __future__ import annotations

import fcntl
import os
import re
import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import pytest
from orchestration.tools import check
from orchestration.components.build import available_models
from orchestration.components.build import build_fmu
from orchestration.tools.check import reference_run
from orchestration.tools.check.junit import attachment

__all__ = ["SystemRun", "build_missing", "assert_metric", "assert_signal", "assert_tracks", "assert_order"]

_PLOT_DIR: Optional[Path] = None

#: the runs the test now running asked ``pza_run`` for (its setup and call), None outside a test
_ASKED: Optional[List["SystemRun"]] = None


def pytest_addoption(parser) -> None:
    group = parser.getgroup("pza-cosim", "pza-cosim co-simulation tests")
    group.addoption("--pza-fmu-dir", metavar="DIR", default=None,
                    help="use the FMUs in DIR (the missing ones are built there); default "
                         "$PZA_FMU_DIR, else a fresh build into a temporary folder")
    group.addoption("--pza-plots", metavar="DIR", default=None,
                    help="where the plots of failed pza-cosim assertions go (default: beside "
                         "--junitxml, else pza-plots/ under the root folder)")


def pytest_configure(config) -> None:
    global _PLOT_DIR
    opt = config.getoption("pza_plots", None)
    xml = getattr(config.option, "xmlpath", None)
    if opt:
        _PLOT_DIR = Path(opt)
    elif xml:
        _PLOT_DIR = Path(xml).resolve().parent / "pza-plots"
    else:
        _PLOT_DIR = Path(str(config.rootpath)) / "pza-plots"


# ====================================================================== the run object
def _read_only(data):
    """``data`` (a RunData) with its time and signal arrays made read-only: the session cache
    hands one run to every test that asks for it, and a test that changed an array in place
    would fail a later one (diagnosed as a coupling error).  A test that wants to change one
    takes a copy (``run.get("plant.x").copy()``)."""
    if data is not None:
        for arr in [data.time, *data.signals.values()]:
            if hasattr(arr, "flags"):
                arr.flags.writeable = False
    return data


class SystemRun:
    """One co-simulated system: ``spec`` (:class:`~orchestration.tools.check.SystemSpec`),
    ``data`` (:class:`~orchestration.tools.check.RunData`), with its metrics and reference.
    Its arrays are read-only (shared by the tests of a session)."""

    def __init__(self, spec, data, fmu_dir: Path):
        self.spec, self.data, self.fmu_dir = spec, _read_only(data), fmu_dir
        self._reference = None
        #: the tests (node ids) that read :attr:`verdict` or :attr:`error`: they took note of it
        self.looked_at: set = set()

    def __repr__(self) -> str:
        return (f"<SystemRun {self.name}: {self.data.verdict}, step {self.spec.step:g} s, "
                f"{self.spec.algorithm}>")

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def verdict(self) -> str:
        """``"ok"``, ``"unstable"`` (stopped by the guard) or ``"error"``.  A test that reads
        it (or :attr:`error`) may assert on a failed run; one that does not fails with the
        run's error (:func:`pytest_runtest_makereport`)."""
        self._looked_at()
        return self.data.verdict

    @property
    def error(self) -> Optional[str]:
        self._looked_at()
        return self.data.error

    def _looked_at(self) -> None:
        if _CURRENT is not None:
            self.looked_at.add(_CURRENT)

    @property
    def time(self):
        return self.data.time

    def get(self, name: str):
        """A recorded signal, e.g. ``run.get("plant.x")`` [SI units]."""
        return self.data.get(name)

    __getitem__ = get

    @property
    def reference(self):
        """The monolithic reference of the same diagram (:class:`RunData`, computed once)."""
        if self._reference is None:

            self._reference = _read_only(reference_run(self.spec, list(self.data.signals)))
        return self._reference

    def metric(self, name: str, window: Optional[str] = None) -> Any:
        """A metric of docs/check.md (``settling_time``, ``overshoot``, ...) in ``window``
        (default: the system's primary window)."""

        if name not in check.METRICS:
            raise ValueError(f"unknown metric {name!r} (known: {', '.join(check.METRICS)})")
        if self.data.verdict == "error":
            raise RuntimeError(f"run {self.name} failed: {self.data.error}")
        win = None
        if name != "stable":
            key = window or self.spec.primary
            if key not in self.spec.windows:
                raise ValueError(f"system {self.name} has no window {key!r} (its windows: "
                                 f"{', '.join(self.spec.windows) or 'none'})")
            win = self.spec.windows[key]
        ref = self.reference if name == "max_reference_diff" else None
        return check._metric(self.spec, self.data, name, win, ref)


# ====================================================================== fixtures
@pytest.fixture(scope="session")
def pza_fmu_dir(request, tmp_path_factory) -> Path:
    """The FMU folder of the session: every FMU of the catalogue, built once."""

    given = request.config.getoption("pza_fmu_dir", None) or os.environ.get("PZA_FMU_DIR")
    out = Path(given) if given else tmp_path_factory.mktemp("pza-fmus")
    build_missing(out)
    return out


#: the lock file beside the FMUs while one process builds the missing ones
BUILD_LOCK = ".pza-build.lock"


def build_missing(out: Path) -> List[str]:
    """Build the FMUs missing from ``out``, one process at a time: under pytest-xdist every
    worker's session calls this with the same ``--pza-fmu-dir``; the first takes the lock and
    builds, the others wait for it and find the FMUs there (each FMU is also written under a
    temporary name of its own and renamed into place, so a reader never sees half of one).
    Returns the models this call built."""
    out = Path(out)
    built: List[str] = []
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / BUILD_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # blocks until the other builder is done
        for model in available_models():
            if not (out / f"{model}.fmu").is_file():
                build_fmu(model, out)
                built.append(model)
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    return built


@pytest.fixture(scope="session")
def pza_run(pza_fmu_dir):
    """``pza_run(scenario, run, *, set=None, step=None, stop=None, algorithm=None,
    output=None, windows=None, ssp=None, name=None)`` -> :class:`SystemRun`; the keys are
    those of a spec's ``[[system]]`` (docs/check.md).  The same system is run once per
    session.  A bad system raises :class:`~orchestration.tools.check.SpecError`."""

    cache: Dict[str, SystemRun] = {}

    def run(scenario: Optional[str] = None, run: Optional[str] = None, **keys) -> SystemRun:
        item = {k: v for k, v in dict(scenario=scenario, run=run, **keys).items()
                if v is not None}
        spec = check.system_spec(item, pza_fmu_dir)
        key = repr(sorted(item.items(), key=lambda kv: kv[0]))
        if key not in cache:
            data = check.run_system(spec, pza_fmu_dir, list(spec.recorded))
            cache[key] = SystemRun(spec, data, pza_fmu_dir)
        if _ASKED is not None:
            _ASKED.append(cache[key])
        return cache[key]

    return run


#: the node id of the test now running (setup, call), None outside a test
_CURRENT: Optional[str] = None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    global _ASKED, _CURRENT
    _ASKED, _CURRENT = [], item.nodeid
    return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A test that asked ``pza_run`` for a run that failed fails with the run's error, even
    when it asserts nothing (a failed run never passes a test); one that read the run's
    ``verdict`` or ``error`` judged it itself."""
    global _ASKED, _CURRENT
    report = yield
    if call.when == "call" and report.passed and _ASKED and item.nodeid == _CURRENT:
        failed = [r for r in dict.fromkeys(_ASKED)
                  if r.data.verdict == "error" and item.nodeid not in r.looked_at]
        if failed:
            report.outcome = "failed"
            report.longrepr = "\n".join(
                f"pza_run: run {r.name} failed: {r.data.error} (a test that asks for a run "
                "that failed fails; read run.verdict or run.error to assert on the failure)"
                for r in failed)
    if call.when == "teardown":
        _ASKED, _CURRENT = None, None
    return report


class _Checker:
    """The assertion helpers of one test (plots named after it)."""

    def __init__(self, nodeid: str, folder: Optional[Path] = None):
        self.nodeid = nodeid
        self.folder = folder  # the test file's folder: a relative expected CSV is found there
        self.count = 0

    def _plot(self) -> Optional[Path]:
        if _PLOT_DIR is None:
            return None
        self.count += 1
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.nodeid).strip("_")
        return _PLOT_DIR / f"{stem}_{self.count}.png"

    def metric(self, run: SystemRun, metric: str, **bounds) -> Any:
        __tracebackhide__ = True
        return assert_metric(run, metric, plot=self._plot(), **bounds)

    def signal(self, run: SystemRun, signal: str, **bounds) -> Any:
        __tracebackhide__ = True
        return assert_signal(run, signal, plot=self._plot(), **bounds)

    def tracks(self, run: SystemRun, expected: Union[str, Path], **keys) -> Any:
        __tracebackhide__ = True
        keys.setdefault("base", self.folder)
        return assert_tracks(run, expected, plot=self._plot(), **keys)

    def order(self, runs: Sequence[SystemRun], metric: str, **keys) -> Any:
        __tracebackhide__ = True
        return assert_order(runs, metric, plot=self._plot(), **keys)


@pytest.fixture
def pza_check(request) -> _Checker:
    """Assertion helpers (``metric``, ``signal``, ``tracks``, ``order``) for this test."""
    path = getattr(request.node, "path", None)
    return _Checker(request.node.nodeid, Path(path).parent if path is not None else None)


# ====================================================================== the helpers
def _requires(requires: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    return {"requires": dict(requires)} if requires else {}


def _assert(runs: Sequence[SystemRun], item: Dict[str, Any], plot: Optional[Path]) -> Any:
    """Evaluate one assertion (keys of a spec's ``[[assert]]``) on ``runs``; raise an
    AssertionError that says what was measured, the bound, the reference's verdict, the plot."""
    __tracebackhide__ = True  # the user's line, not these, in pytest's report

    systems = {r.name: r.spec for r in runs}
    if len(systems) != len(runs):
        raise ValueError(f"the runs {[r.name for r in runs]} share a name: give each its own "
                         "(pza_run(..., name=...))")
    a = check.assertion({k: v for k, v in item.items() if v is not None}, systems,
                        where="pza_check")
    data = {r.name: r.data for r in runs}
    refs = {r.name: r.reference for r in runs if a.metric == "max_reference_diff"}
    o = check.evaluate(a, systems, data, refs)
    if o.status == "pass":
        return o.measured
    if o.status == "fail":
        refs = {r.name: r.reference for r in runs}
        check._against_reference(o, systems, refs)
        if plot is not None:
            try:
                o.plot = check.plot_outcome(o, systems, data, refs, plot)
                # on the test's captured stdout: in the JUnit XML with
                # -o junit_logging=system-out, where GitLab attaches it to the test case
                print(attachment(o.plot))
            except Exception as exc:  # noqa: BLE001 - the verdict matters more than its plot
                o.detail = f"(no plot: {exc})"
    steps = ", ".join(f"{r.name} at step {r.spec.step:g} s, {r.spec.algorithm}" for r in runs)
    raise AssertionError(f"{check.format_outcome(o)} [{steps}]" + (f" {o.detail}" if o.detail
                                                                    and o.status == "fail"
                                                                    else ""))


def assert_metric(run: SystemRun, metric: str, *, min: Optional[float] = None,
                  max: Optional[float] = None, equals: Optional[bool] = None,
                  window: Optional[str] = None, requires: Optional[Mapping[str, Any]] = None,
                  plot: Optional[Path] = None, name: Optional[str] = None) -> Any:
    """Assert ``min <= metric <= max`` (``equals`` for ``stable``) in ``window``; return the
    measured value.  ``requires = {"max_step": h, "algorithm": [...]}`` states the step and
    algorithms the bound was written for (a run outside them is an error)."""
    __tracebackhide__ = True
    return _assert([run], dict(system=run.name, metric=metric, min=min, max=max, equals=equals,
                               window=window, name=name, **_requires(requires)), plot)


def assert_signal(run: SystemRun, signal: str, *, min: Optional[float] = None,
                  max: Optional[float] = None, abs_max: Optional[float] = None,
                  window: Optional[Tuple[float, float]] = None,
                  requires: Optional[Mapping[str, Any]] = None, plot: Optional[Path] = None,
                  name: Optional[str] = None) -> Any:
    """Assert bounds on a recorded signal over ``window = (t0, t1)`` [s] (default: the run)."""
    __tracebackhide__ = True
    return _assert([run], dict(system=run.name, signal=signal, min=min, max=max,
                               abs_max=abs_max, window=list(window) if window else None,
                               name=name, **_requires(requires)), plot)


def assert_tracks(run: SystemRun, expected: Union[str, Path], *, tolerance: float,
                  signal: Optional[str] = None, column: Optional[str] = None,
                  window: Optional[Tuple[float, float]] = None,
                  requires: Optional[Mapping[str, Any]] = None, plot: Optional[Path] = None,
                  name: Optional[str] = None, base: Union[str, Path, None] = None) -> Any:
    """Assert max |signal - expected| <= tolerance at the times of the CSV ``expected``
    (columns ``time`` and ``column``, default the signal's name; ``signal`` defaults to the
    system's output).  A relative ``expected`` is found in ``base``: the test file's folder
    (``pza_check.tracks``), else the folder of the file that calls this function, never the
    working folder (which depends on where pytest was started)."""
    __tracebackhide__ = True
    expected = Path(expected)
    if not expected.is_absolute():
        if base is None:
            base = Path(sys._getframe(1).f_code.co_filename).resolve().parent
        expected = Path(base) / expected
    return _assert([run], dict(system=run.name, signal=signal or run.spec.output,
                               expected=str(expected.resolve()), column=column,
                               tolerance=tolerance, window=list(window) if window else None,
                               name=name, **_requires(requires)), plot)


def assert_order(runs: Sequence[SystemRun], metric: str, *, window: Optional[str] = None,
                 plot: Optional[Path] = None, name: Optional[str] = None) -> Any:
    """Assert that ``metric`` strictly increases along ``runs``."""
    __tracebackhide__ = True
    return _assert(list(runs), dict(order=[r.name for r in runs], metric=metric, window=window,
                                    name=name), plot)
