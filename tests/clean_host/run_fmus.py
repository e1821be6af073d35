"""Load every FMU given on the command line in this one process and run each with fmpy.

    python run_fmus.py STOP STEP A.fmu [B.fmu ...]

Prints [{"<output>": [values...]}, ...] as JSON, one entry per FMU in the order given.
"""
import json
import sys

from fmpy import read_model_description, simulate_fmu

stop, step = float(sys.argv[1]), float(sys.argv[2])
out = []
for path in sys.argv[3:]:
    md = read_model_description(path)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    res = simulate_fmu(path, stop_time=stop, step_size=step, output_interval=step,
                       output=outputs, debug_logging=True,
                       logger=lambda *args: None)
    out.append({name: res[name].tolist() for name in outputs})
print(json.dumps(out))
