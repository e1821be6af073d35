"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run, so CI results are repeatable.
settings.register_profile("repeatable", derandomize=True, deadline=None)
settings.load_profile("repeatable")

from orchestration.components.build import available_models, build_fmu
from orchestration.engine.fmu import FMUPackage


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """A folder holding every FMU of the catalogue that this source tree has, freshly built."""
    out = tmp_path_factory.mktemp("fmus")
    for model in available_models():
        build_fmu(model, out)
    return out


@pytest.fixture(scope="session")
def fmi3_dir(tmp_path_factory) -> Path:
    """The FMI 3.0 set (``pza-cosim build --fmi 3``), freshly built; skipped without pythonfmu3
    (``pip install pza-cosim[fmi3]``; CI installs it)."""
    pytest.importorskip("pythonfmu3", reason="the FMI 3.0 set is built with pythonfmu3")
    out = tmp_path_factory.mktemp("fmus3")
    for model in available_models():
        build_fmu(model, out, fmi=3)
    return out


@pytest.fixture(scope="session")
def fmu_package(fmu_dir):
    """``fmu_package("Sum")``: the built FMU as an :class:`FMUPackage` (extracted once)."""
    cache = {}

    def get(model: str) -> FMUPackage:
        if model not in cache:
            path = fmu_dir / f"{model}.fmu"
            if not path.is_file():
                pytest.fail(f"FMU {model} was not built (no source in pza_fmu_src?)")
            cache[model] = FMUPackage(path)
        return cache[model]

    yield get
    for pkg in cache.values():
        pkg.cleanup()


@pytest.fixture
def fmu_instance(fmu_package):
    """``fmu_instance("Sum", "sum1", k1=2.0)``: an initialized instance, closed after the test.

    ``t0`` is the experiment's start time (not ``start_time``: SignalSource has a parameter of
    that name)."""
    made = []

    def make(model: str, name: str = "instance", t0: float = 0.0, **parameters):
        inst = fmu_package(model).instantiate(name)
        made.append(inst)
        inst.initialize(start_time=t0, parameters=parameters)
        return inst

    yield make
    for inst in made:
        inst.close()


#: fixtures that need the built FMUs (or a host made for them): a test that asks for one is not
#: in the fast lane
FMU_FIXTURES = {"fmu_dir", "fmu_package", "fmu_instance", "clean_python", "c_host", "sum_dir",
                "sum_md", "faulty_fmu", "pza_fmu_dir", "unrecorded_fmus", "two_versions", "fmi3_dir"}
FMU_FOLDER = Path(__file__).resolve().parent / "fmus"  # the built FMUs' own tier


def pytest_collection_modifyitems(config, items):
    """Mark ``fmus`` every test that uses the built FMUs, so that the fast lane
    (``-m "not fmus and not slow"``: cores, the engine on mock slaves, metrics, references) is
    FMU-free by construction, not by a list kept by hand."""
    for item in items:
        if FMU_FIXTURES & set(getattr(item, "fixturenames", ())) \
                or FMU_FOLDER in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.fmus)
