"""The hostile user's harness: cases run in child processes, a crash costs one case, not the run.

``run_cases(cases)`` starts ``python hostile.py RESULTS.jsonl`` with the cases on stdin; the
child runs them one after the other and appends one JSON line per finished case to the results
file (not stdout: pythonfmu's native layer writes to the process's stdout and stderr itself).
When the child dies (a segmentation fault, an abort), the first case without a result is marked
``crashed`` with the signal, and a new child takes the cases after it.  Cases that cannot crash
the process (argument checks) share one child; the FMU cases of one model share one child, as
they would share a host.

Case kinds (``case["kind"]``):

* ``cli``: ``orchestration.cli.main(argv)`` in ``cwd``; the result holds the exit code, the
  stderr lines (tqdm's progress lines removed) and whether a traceback was printed;
* ``fmu``: one hostile call sequence of :data:`FMU_CASES` on a freshly instantiated FMU through
  fmpy's raw FMI layer; the result holds the FMI statuses, the FMU's logged messages and
  whether a fresh instance of the same FMU still runs afterwards.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
if str(HERE.parent) not in sys.path:  # tests/, for the seal of serialized states (the child)
    sys.path.append(str(HERE.parent))
from fmu_state_seal import seal, unseal  # noqa: E402


# ====================================================================== parent side
def run_cases(cases: List[Dict[str, Any]], timeout: float = 300.0,
              env: Optional[Dict[str, str]] = None) -> List[Dict[str, Any]]:
    """Run ``cases`` in child processes; one result per case, in order (see the module doc).
    ``env``: variables set for the children on top of this process's."""
    results: List[Dict[str, Any]] = []
    todo = list(cases)
    env = dict(os.environ, **(env or {}))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get(
        "PYTHONPATH", "").split(os.pathsep) if p])
    env.setdefault("MPLBACKEND", "Agg")
    while todo:
        with tempfile.NamedTemporaryFile("r", suffix=".jsonl", delete=False) as fh:
            out = Path(fh.name)
        try:
            proc = subprocess.run([sys.executable, str(Path(__file__)), str(out)],
                                  input=json.dumps(todo), text=True, capture_output=True,
                                  timeout=timeout, env=env, cwd=str(ROOT))
            done = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
        finally:
            out.unlink(missing_ok=True)
        results += done
        todo = todo[len(done):]
        if todo:
            if proc.returncode == 0:
                raise RuntimeError(f"the child stopped early without dying: {proc.stderr[-2000:]}")
            sig = -proc.returncode if proc.returncode < 0 else None
            results.append(dict(todo[0], crashed=True, returncode=proc.returncode,
                                signal=signal.Signals(sig).name if sig else None,
                                stderr_tail=proc.stderr[-2000:]))
            todo = todo[1:]
    return results


# ====================================================================== child side: cli
def _strip_progress(text: str) -> List[str]:
    lines = []
    for line in text.replace("\r", "\n").splitlines():
        if not line.strip() or "step/s" in line or "it/s" in line or "point/s" in line or \
                "s/step" in line or "s/it" in line or "|" in line and "%" in line:
            continue
        lines.append(line)
    return lines


def _run_cli(case: Dict[str, Any]) -> Dict[str, Any]:
    from orchestration.cli import main

    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    cwd = os.getcwd()
    os.chdir(case.get("cwd") or cwd)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                rc = main(list(case["argv"]))
            except SystemExit as exc:  # argparse
                rc = exc.code if isinstance(exc.code, int) else 2
            except BaseException as exc:  # noqa: BLE001 - the finding itself
                import traceback
                traceback.print_exc()
                rc = f"raised {type(exc).__name__}"
    finally:
        os.chdir(cwd)
    text = err.getvalue()
    return {"wall_s": time.perf_counter() - t0, "rc": rc, "stderr": _strip_progress(text),
            "stdout": out.getvalue()[-2000:],
            "traceback": "Traceback (most recent call last)" in text}


# ====================================================================== child side: fmu
class Raw:
    """One FMU instance through fmpy's FMU2Slave, statuses as numbers, log kept."""

    def __init__(self, unzip: str, md, name: str = "hostile"):
        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE,
                               fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)

        self.md = md
        self.log: List[str] = []

        def logger(component, instance, status, category, message):
            self.log.append(message.decode(errors="replace") if message else "")

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate(loggingOn=True, callbacks=cb)
        self.vars = {v.name: v for v in md.modelVariables}

    def call(self, fn: str, *args) -> int:
        from fmpy.fmi1 import FMICallException

        try:
            getattr(self.s, fn)(*args)
            return 0
        except FMICallException as exc:
            return int(exc.status)

    def raw(self, fn: str, *args) -> int:
        return int(getattr(self.s.dll, fn)(self.s.component, *args))

    def init(self, t0: float = 0.0) -> None:
        assert self.call("setupExperiment", None, t0, None) == 0
        assert self.call("enterInitializationMode") == 0
        assert self.call("exitInitializationMode") == 0

    def vr(self, pred) -> Optional[int]:
        v = next((v for v in self.md.modelVariables if pred(v)), None)
        return None if v is None else v.valueReference

    def serialize(self) -> bytes:
        state = self.s.getFMUstate()
        data = bytes(self.s.serializeFMUstate(state))
        self.s.freeFMUstate(state)
        return data

    def set_serialized(self, data: bytes) -> int:
        """fmi2DeSerializeFMUstate then fmi2SetFMUstate; the worse of the two statuses."""
        from fmpy.fmi1 import FMICallException

        try:
            state = self.s.deSerializeFMUstate(data)
        except FMICallException as exc:
            return int(exc.status)
        st = self.call("setFMUstate", state)
        self.call("freeFMUstate", state)
        return st

    def close(self) -> None:
        try:
            self.s.freeInstance()
        except Exception:  # noqa: BLE001
            pass


H = 1e-3


def _other_model(model: str) -> str:
    return "Sum" if model != "Sum" else "TransportDelay"


def _c_dostep_before_init(r, ctx):
    return [r.call("doStep", 0.0, H)], ["fmi2DoStep is not allowed", "instantiated"]


def _c_dostep_in_init_mode(r, ctx):
    r.call("setupExperiment", None, 0.0, None)
    r.call("enterInitializationMode")
    return [r.call("doStep", 0.0, H)], ["fmi2DoStep is not allowed", "initialization mode"]


def _c_dostep_after_terminate(r, ctx):
    r.init()
    r.call("doStep", 0.0, H)
    r.call("terminate")
    return [r.call("doStep", H, H)], ["fmi2DoStep is not allowed", "terminated"]


def _c_exit_without_enter(r, ctx):
    r.call("setupExperiment", None, 0.0, None)
    return [r.call("exitInitializationMode")], ["fmi2ExitInitializationMode is not allowed"]


def _c_enter_twice(r, ctx):
    r.call("setupExperiment", None, 0.0, None)
    r.call("enterInitializationMode")
    return [r.call("enterInitializationMode")], ["fmi2EnterInitializationMode is not allowed"]


def _c_setup_after_init(r, ctx):
    r.init()
    return [r.call("setupExperiment", None, 0.0, None)], ["fmi2SetupExperiment is not allowed"]


def _c_terminate_twice(r, ctx):
    r.init()
    r.call("terminate")
    return [r.call("terminate")], ["fmi2Terminate is not allowed", "terminated"]


def _c_set_real_on_output(r, ctx):
    vr = r.vr(lambda v: v.causality == "output" and v.type == "Real")
    r.init()
    return [r.call("setReal", [vr], [1.0])], ["can only be read"]


def _c_set_real_unknown_vr(r, ctx):
    r.init()
    return [r.call("setReal", [987654], [1.0])], ["no variable has the value reference 987654"]


def _c_set_integer_on_real(r, ctx):
    vr = r.vr(lambda v: v.causality == "parameter" and v.type == "Real")
    if vr is None:
        vr = r.vr(lambda v: v.causality == "input" and v.type == "Real")
    return [r.call("setInteger", [vr], [1])], ["is a Real variable"]


def _c_get_real_unknown_vr(r, ctx):
    r.init()
    return [r.call("getReal", [987654])], ["no variable has the value reference 987654"]


def _c_get_integer_on_real(r, ctx):
    vr = r.vr(lambda v: v.causality == "output" and v.type == "Real")
    r.init()
    return [r.call("getInteger", [vr])], ["is a Real variable"]


def _c_set_string(r, ctx):
    return [r.call("setString", [0], ["x"])], ["no String variables"]


def _c_comm_point_jump(r, ctx):
    r.init()
    r.call("doStep", 0.0, H)
    return [r.call("doStep", 0.5, H)], ["does not follow", "t + h"]


def _c_comm_point_back(r, ctx):
    r.init()
    r.call("doStep", 0.0, H)
    r.call("doStep", H, H)
    return [r.call("doStep", 0.0, H)], ["does not follow"]


def _c_deserialize_garbage_twice_then_step(r, ctx):
    r.init()
    a = r.set_serialized(b"\x00\xffgarbage")
    b = r.set_serialized(b"not json either")
    step = r.call("doStep", 0.0, H)
    return [a, b, ("ok", step)], ["not a serialized FMU state"]


def _c_deserialize_empty(r, ctx):
    r.init()
    return [r.set_serialized(b"")], ["not a serialized FMU state"]


def _c_deserialize_json_list(r, ctx):
    r.init()
    return [r.set_serialized(seal(b"[1, 2, 3]"))], ["not an FMU state"]


def _c_state_of_other_model(r, ctx):
    other = ctx["open"](_other_model(ctx["model"]))
    try:
        other.init()
        data = other.serialize()
    finally:
        other.close()
    r.init()
    return [r.set_serialized(data)], [f"of the FMU model '{_other_model(ctx['model'])}'"]


def _c_memory_state_of_other_model(r, ctx):
    other = ctx["open"](_other_model(ctx["model"]))
    r.init()
    try:
        other.init()
        state = other.s.getFMUstate()
        st = r.call("setFMUstate", state)
        other.s.freeFMUstate(state)
    finally:
        other.close()
    return [st], [f"of the FMU model '{_other_model(ctx['model'])}'"]


def _c_state_of_other_build(r, ctx):
    r.init()
    state = json.loads(unseal(r.serialize()))
    state["fmu"]["guid"] = "{00000000-0000-0000-0000-000000000000}"
    return [r.set_serialized(seal(json.dumps(state).encode()))], ["another build"]


def _c_state_of_other_version(r, ctx):
    r.init()
    state = json.loads(unseal(r.serialize()))
    state["fmu"]["format"] = "pza-cosim-fmu-state/0"
    return [r.set_serialized(seal(json.dumps(state).encode()))], ["of this version"]


def _c_state_damaged(r, ctx):
    r.init()
    state = json.loads(unseal(r.serialize()))
    state["values"].popitem()
    return [r.set_serialized(seal(json.dumps(state).encode()))], ["damaged"]


def _c_fixed_parameter_after_init(r, ctx):
    v = next((v for v in r.md.modelVariables if v.causality == "parameter"
              and v.variability == "fixed" and v.type == "Real"), None)
    r.init()
    return [r.call("setReal", [v.valueReference], [float(v.start or 0.0) + 0.0])], \
        [f"'{v.name}' is fixed"]


def _c_nan_input(r, ctx):
    v = next(v for v in r.md.modelVariables if v.causality == "input" and v.type == "Real")
    r.init()
    return [r.call("setReal", [v.valueReference], [float("nan")])], [f"'{v.name}'", "finite"]


def _c_step_zero(r, ctx):
    r.init()
    return [r.call("doStep", 0.0, 0.0)], ["step size", "> 0"]


def _c_own_state_round_trip(r, ctx):  # the control: what must keep working
    r.init()
    r.call("doStep", 0.0, H)
    data = r.serialize()
    r.call("doStep", H, H)
    st = r.set_serialized(data)
    return [("ok", st), ("ok", r.call("doStep", H, H))], []


#: name -> (function(raw, ctx) -> (statuses, expected log words), applies(md) -> bool)
FMU_CASES: Dict[str, Any] = {
    "doStep before initialization": (_c_dostep_before_init, None),
    "doStep in initialization mode": (_c_dostep_in_init_mode, None),
    "doStep after terminate": (_c_dostep_after_terminate, None),
    "exitInitializationMode without enter": (_c_exit_without_enter, None),
    "enterInitializationMode twice": (_c_enter_twice, None),
    "setupExperiment after initialization": (_c_setup_after_init, None),
    "terminate twice": (_c_terminate_twice, None),
    "setReal on an output": (_c_set_real_on_output, None),
    "setReal of an unknown value reference": (_c_set_real_unknown_vr, None),
    "setInteger on a Real variable": (_c_set_integer_on_real, None),
    "getReal of an unknown value reference": (_c_get_real_unknown_vr, None),
    "getInteger on a Real output": (_c_get_integer_on_real, None),
    "setString (no String variables)": (_c_set_string, None),
    "communication point jumps ahead": (_c_comm_point_jump, None),
    "communication point goes back without a state": (_c_comm_point_back, None),
    "two garbage states deserialized, then doStep": (_c_deserialize_garbage_twice_then_step,
                                                     None),
    "empty state deserialized": (_c_deserialize_empty, None),
    "JSON that is no state deserialized": (_c_deserialize_json_list, None),
    "serialized state of another FMU model": (_c_state_of_other_model, None),
    "in-memory state of another FMU model": (_c_memory_state_of_other_model, None),
    "state of another build (GUID)": (_c_state_of_other_build, None),
    "state of another format version": (_c_state_of_other_version, None),
    "damaged state (a value missing)": (_c_state_damaged, None),
    "fixed parameter set after initialization": (
        _c_fixed_parameter_after_init,
        lambda md: any(v.causality == "parameter" and v.variability == "fixed"
                       and v.type == "Real" for v in md.modelVariables)),
    "NaN on an input": (_c_nan_input, lambda md: any(v.causality == "input"
                                                     for v in md.modelVariables)),
    "step size 0": (_c_step_zero, None),
    "own state round trip (control)": (_c_own_state_round_trip, None),
}

_PACKAGES: Dict[str, Any] = {}


def _package(fmu_dir: str, model: str):
    if model not in _PACKAGES:
        from fmpy import extract, read_model_description

        path = str(Path(fmu_dir) / f"{model}.fmu")
        _PACKAGES[model] = (extract(path), read_model_description(path))
    return _PACKAGES[model]


def fmu_case_applies(md, name: str) -> bool:
    applies = FMU_CASES[name][1]
    return applies is None or applies(md)


def _run_fmu(case: Dict[str, Any]) -> Dict[str, Any]:
    fmu_dir, model, name = case["fmu_dir"], case["model"], case["case"]

    def open_(m):
        unzip, md = _package(fmu_dir, m)
        return Raw(unzip, md, name=m.lower())

    fn = FMU_CASES[name][0]
    r = open_(model)
    try:
        statuses, words = fn(r, {"model": model, "open": open_})
        log = list(r.log)
    finally:
        r.close()
    fresh = open_(model)  # the host and the FMU still work
    try:
        fresh.init()
        alive = all(fresh.call("doStep", k * H, H) == 0 for k in range(3))
    finally:
        fresh.close()
    return {"statuses": statuses, "words": words, "log": log[-6:], "alive": alive}


def _main(out_path: str) -> int:
    cases = json.loads(sys.stdin.read())
    with open(out_path, "a", encoding="utf-8") as out:
        for case in cases:
            if case["kind"] == "cli":
                res = _run_cli(case)
            else:
                res = _run_fmu(case)
            out.write(json.dumps(dict(case, **res), default=str) + "\n")
            out.flush()
            os.fsync(out.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1]))
