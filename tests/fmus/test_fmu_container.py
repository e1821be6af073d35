"""The FMU Container (fmu-manipulation-toolbox 2.0, its ``fmucontainer``) with the pza-cosim
FMUs, FMI 2.0 and FMI 3.0 (issue 25): a SignalSource (a 10 V step at 0) feeding a
PiezoActuator, packed into one container FMU, run by fmpy.

The reference is the same PiezoActuator run alone by fmpy's own ``simulate_fmu`` with
``u = 10 V``: the container exchanges the values of the previous communication point (its
parallel mode), and the step source's output is 10 V from t = 0, so the plant sees 10 V over
every step either way.  Skipped without the toolbox (``pip install fmu-manipulation-toolbox``;
``.ci/run`` installs it).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

fmt = pytest.importorskip("fmu_manipulation_toolbox.assembly",
                          reason="the FMU Container is fmu-manipulation-toolbox's "
                                 "(pip install fmu-manipulation-toolbox)")
from fmpy import read_model_description, simulate_fmu  # noqa: E402

H = 1e-3      # [s] the container's step and the output interval
STOP = 0.2    # [s]
U = 10.0      # [V] the step's amplitude
DESCRIPTION = f"""rule;from_fmu;from_port;to_fmu;to_port
FMU;SignalSource.fmu;;;
FMU;PiezoActuator.fmu;;;
LINK;SignalSource.fmu;y;PiezoActuator.fmu;u
OUTPUT;PiezoActuator.fmu;x;;x
START;SignalSource.fmu;waveform;1;
START;SignalSource.fmu;amplitude;{U};
"""
#: (FMI version of the embedded FMUs, FMI version of the container's interface)
KINDS = [(2, 2), (3, 3), (3, 2), (2, 3)]


def _container(tmp_path, folder, inner, outer):
    work = tmp_path / f"fmi{inner}_in_fmi{outer}"
    work.mkdir()
    for model in ("SignalSource", "PiezoActuator"):
        shutil.copy(Path(folder) / f"{model}.fmu", work)
    (work / "loop.csv").write_text(DESCRIPTION)
    assembly = fmt.Assembly("loop.csv", default_step_size=H, fmu_directory=work)
    assembly.make_fmu(fmi_version=outer)
    return work / "loop.fmu"


@pytest.fixture(scope="module")
def reference(fmu_dir):
    """x [m] of the FMI 2.0 PiezoActuator alone, u = 10 V, run by fmpy's simulate_fmu."""
    return simulate_fmu(str(Path(fmu_dir) / "PiezoActuator.fmu"), stop_time=STOP, step_size=H,
                        output_interval=H, start_values={"u": U}, output=["x"])


@pytest.mark.parametrize("inner,outer", KINDS, ids=[f"fmi{i}-in-fmi{o}" for i, o in KINDS])
def test_a_container_of_pza_cosim_fmus_runs_and_gives_the_plant_s_numbers(
        fmu_dir, fmi3_dir, tmp_path, reference, inner, outer):
    fmu = _container(tmp_path, fmu_dir if inner == 2 else fmi3_dir, inner, outer)
    assert read_model_description(str(fmu)).fmiVersion == f"{outer}.0"
    result = simulate_fmu(str(fmu), stop_time=STOP, step_size=H, output_interval=H, output=["x"])
    assert np.array_equal(result["time"], reference["time"])
    assert reference["x"][-1] > 1e-6  # [m] the plant moved (10 V: about 2 um after 0.2 s)
    assert np.array_equal(result["x"], reference["x"])
