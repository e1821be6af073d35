"""What pythonfmu 0.7.0 and pythonfmu3 0.3.4 take from a host and the native loader now refuses
(issue 26 item 6): a second fmiXFreeInstance, a pointer the FMU never returned, a call on a
freed instance, a wrong GUID (instantiationToken), a missing resources folder, a serialized
state with a bit flipped.

Each case runs in a C host with no Python in it (``tests/native/c_host_refusals.c``, compiled
for FMI 2.0 and, with ``-DFMI3``, for FMI 3.0), one process per case, so that a crash is an
exit status.  Measured before the loader refused them (2026-12-24, the same host on the FMUs
built from the previous loader): a second free aborted the host (FMI 2.0: glibc's "double free
detected in tcache 2", status 134; FMI 3.0: SIGSEGV), a doStep on a freed instance and a stray
pointer crashed it (SIGSEGV), a wrong GUID was accepted, and of the 2,392 one-bit flips of
Sum's serialized FMI 2.0 state every one deserialized and 292 were set as if they were the
state saved.  A missing resources folder was refused already (by the loader's resource check).
The seal is checked against an FNV-1a written again in Python (``tests/fmu_state_seal.py``).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmu_state_seal import HEADER, MAGIC, seal, unseal
from orchestration.engine.fmu import FMUError, FMUPackage

HERE = Path(__file__).resolve().parents[1]
ONLY_PATH = {"PATH": "/usr/bin:/bin"}
WRONG = "{00000000-0000-0000-0000-000000000000}"
#: the FMI call names per version, as the log lines must name them
CALLS = {2: dict(free="fmi2FreeInstance", step="fmi2DoStep", deserialize="fmi2DeSerializeFMUstate",
                 guid="fmuGUID", location="fmuResourceLocation"),
         3: dict(free="fmi3FreeInstance", step="fmi3DoStep", deserialize="fmi3DeserializeFMUState",
                 guid="instantiationToken", location="resourcePath")}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """{2: the FMI 2.0 host, 3: the FMI 3.0 host}, compiled."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler (cc/gcc) on this machine: the build needs one too")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    out = tmp_path_factory.mktemp("c_host_refusals")
    made = {}
    for fmi, flags in ((2, []), (3, ["-DFMI3"])):
        made[fmi] = out / f"c_host_refusals{fmi}"
        subprocess.run([cc, "-O1", "-Wall", *flags, f"-I{headers}",
                        str(HERE / "native" / "c_host_refusals.c"), "-o", str(made[fmi]), "-ldl"],
                       check=True)
    return made


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request):
    return request.param


@pytest.fixture
def unpacked(request, fmi, tmp_path):
    """``unpacked(model)`` -> (folder, modelIdentifier, GUID) of the FMU of version ``fmi``."""
    folder = request.getfixturevalue("fmu_dir" if fmi == 2 else "fmi3_dir")

    def get(model="Sum"):
        fmu = Path(folder) / f"{model}.fmu"
        md = read_model_description(str(fmu))
        dest = tmp_path / model
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(dest)
        for so in dest.glob("binaries/*/*.so"):
            so.chmod(0o755)
        return str(dest), md.coSimulation.modelIdentifier, \
            md.guid if fmi == 2 else md.instantiationToken
    return get


def _run(host, case, folder, model, guid):
    return subprocess.run([str(host), case, folder, model, guid], capture_output=True, text=True,
                          env=ONLY_PATH, timeout=120)


def _logged(proc):
    return [line for line in proc.stderr.splitlines() if line.startswith("[logStatusError]")]


def test_the_control_every_call_succeeds(hosts, fmi, unpacked):
    proc = _run(hosts[fmi], "ok", *unpacked("PIDController"))
    assert proc.returncode == 0, proc.stderr
    assert "c_host_refusals: ok" in proc.stdout and not _logged(proc)


def test_a_second_free_is_refused_with_a_logged_reason(hosts, fmi, unpacked):
    proc = _run(hosts[fmi], "double-free", *unpacked())
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert "double-free survived" in proc.stdout
    free = CALLS[fmi]["free"]
    assert _logged(proc) == [f"[logStatusError] Sum (3): {free}: the instance 'Sum' was freed "
                             f"already (its {free} was called before): the call is refused"]


def test_a_call_on_a_freed_instance_is_an_error(hosts, fmi, unpacked):
    proc = _run(hosts[fmi], "freed-step", *unpacked())
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert "freed-step returned 3" in proc.stdout  # fmiXError
    assert any(f"{CALLS[fmi]['step']}: the instance 'Sum' was freed already" in line
               for line in _logged(proc))


def test_freeing_a_pointer_the_fmu_never_returned_is_refused_on_stderr(hosts, fmi, unpacked):
    proc = _run(hosts[fmi], "stray-free", *unpacked())
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert "stray-free survived" in proc.stdout
    (line,) = [line for line in proc.stderr.splitlines() if "not an instance" in line]
    assert f"{CALLS[fmi]['free']}(0x" in line and "/Sum.so" in line
    assert "the call is refused" in line


def test_a_wrong_guid_is_refused_naming_both(hosts, fmi, unpacked):
    folder, model, guid = unpacked()
    proc = _run(hosts[fmi], "instantiate", folder, model, WRONG)
    assert proc.returncode == 0 and "instantiate refused" in proc.stdout, proc.stdout
    (line,) = _logged(proc)
    assert f"{CALLS[fmi]['guid']} '{WRONG}' is not this FMU's ({guid}, in {folder}/resources/" \
        "fmu_guid.txt)" in line
    # the right one is accepted (the control)
    proc = _run(hosts[fmi], "instantiate", folder, model, guid)
    assert proc.returncode == 3 and "instantiate accepted" in proc.stdout, proc.stderr


def test_a_missing_resources_folder_is_refused(hosts, fmi, unpacked):
    folder, model, guid = unpacked()
    shutil.rmtree(Path(folder) / "resources")
    proc = _run(hosts[fmi], "instantiate", folder, model, guid)
    assert proc.returncode == 0 and "instantiate refused" in proc.stdout, proc.stderr
    (line,) = _logged(proc)
    assert f"{CALLS[fmi]['location']} '" in line and "names no resources folder" in line


def test_every_one_bit_flip_of_a_serialized_state_is_refused(hosts, fmi, unpacked):
    proc = _run(hosts[fmi], "flip", *unpacked("PIDController"))
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    flips = int(proc.stdout.split("flip: 0 of ")[1].split()[0])
    assert flips > 8 * HEADER  # the payload's bits, not only the seal's
    lines = _logged(proc)
    assert len(lines) == flips
    deserialize = CALLS[fmi]["deserialize"]
    assert all(line.startswith(f"[logStatusError] PIDController (3): {deserialize}: ")
               and line.endswith(": the state is refused") for line in lines)
    assert sum("the checksum (FNV-1a)" in line for line in lines) == flips - 8 * 16
    assert sum("not a serialized FMU state" in line for line in lines) == 8 * 8  # the magic
    assert sum("its seal says" in line and "bytes, " in line for line in lines) == 8 * 8


# ====================================================================== through fmpy
def test_fmpy_simulate_fmu_which_unpacks_no_model_description_runs(request, fmi):
    """fmpy's simulate_fmu unpacks only the binaries and the resources: the GUID the loader
    checks is the copy the build writes into the resources (build.GUID_RESOURCE)."""
    import fmpy

    folder = request.getfixturevalue("fmu_dir" if fmi == 2 else "fmi3_dir")
    fmu = Path(folder) / "PiezoActuator.fmu"
    with zipfile.ZipFile(fmu) as zf:
        assert zf.read("resources/fmu_guid.txt").decode() == \
            (lambda md: md.guid if fmi == 2 else md.instantiationToken)(
                read_model_description(str(fmu)))
    result = fmpy.simulate_fmu(str(fmu), stop_time=0.01, step_size=1e-3, output_interval=1e-3,
                               start_values={"u": 10.0}, output=["x"])
    assert len(result) == 11 and result["x"][-1] > 0.0  # [m] a positive voltage extends it


@pytest.fixture
def package(request, fmi):
    folder = request.getfixturevalue("fmu_dir" if fmi == 2 else "fmi3_dir")
    pkg = FMUPackage(Path(folder) / "PIDController.fmu")
    yield pkg
    pkg.cleanup()


def test_fmpy_states_are_sealed_and_round_trip(package, fmi):
    """fmpy (which passes the modelDescription's GUID) instantiates and round-trips states; the
    bytes it gets are the seal (checked by an FNV-1a of its own) around the slave's JSON."""
    inst = package.instantiate("pid")
    try:
        inst.initialize()
        inst.set(r=1e-6)
        inst.do_step(0.0, 1e-3)
        state = inst.get_state()
        data = inst.serialize_state(state)
        assert data[:8] == MAGIC
        payload = unseal(data)
        assert json.loads(payload)["fmu"]["model"] == "PIDController"
        inst.do_step(1e-3, 1e-3)
        after = inst.get("u")
        inst.set_state(inst.deserialize_state(data))
        inst.do_step(1e-3, 1e-3)
        assert inst.get("u") == after
        # a digit changed and the seal made again is the slave's to judge (it is a state)
        assert seal(payload) == data
        flipped = bytearray(data)
        flipped[HEADER + len(payload) // 2] ^= 1
        with pytest.raises(FMUError) as err:
            inst.deserialize_state(bytes(flipped))
        assert "the serialized state is damaged: the checksum (FNV-1a)" in str(err.value)
        assert CALLS[fmi]["deserialize"] in str(err.value)
        inst.free_state(state)
    finally:
        inst.close()
