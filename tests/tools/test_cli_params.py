"""`pza-cosim run --params PARAMS.json`: identified plant parameters drive a scenario's plant."""
import json

import pytest

from orchestration import cli


def test_identified_parameters_reach_the_plant(tmp_path, fmu_dir):
    params = tmp_path / "PARAMS.json"
    params.write_text(json.dumps({"K": 130000.0, "D": 200.0, "_meta": {"method": "test"}}))
    out = tmp_path / "run"
    assert cli.main(["run", "fig7", "--params", str(params), "--stop", "0.002",
                     "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    prov = json.loads((out / "fig7_open-loop.json").read_text())
    plant = prov["components"]["plant"]["parameters"]
    assert plant["K"] == 130000.0 and plant["D"] == 200.0
    # --set wins over --params
    assert cli.main(["run", "fig7", "--params", str(params), "--set", "plant.K=125000",
                     "--stop", "0.002", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    prov = json.loads((out / "fig7_open-loop.json").read_text())
    assert prov["components"]["plant"]["parameters"]["K"] == 125000


@pytest.mark.parametrize("content, expected", [
    ('{"Q": 1.0}', "has no variable 'Q'"),
    ('{"K": "stiff"}', "'K' = 'stiff' is not a finite number"),
    ('[1, 2]', "expected an object"),
    ('{"K": ', "not a JSON file"),
], ids=["unknown-parameter", "not-a-number", "not-an-object", "broken-json"])
def test_bad_params_file_is_a_clear_error(tmp_path, fmu_dir, capsys, content, expected):
    params = tmp_path / "PARAMS.json"
    params.write_text(content)
    assert cli.main(["run", "fig7", "--params", str(params), "--stop", "0.001",
                     "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
