"""Run an SSP archive in libcosim (its own SSP parser, parameter handling and fixed-step master).

    python run_ssp_libcosim.py FILE.ssp STOP STEP INSTANCE.VARIABLE [...]

Prints {"time": [...], "<instance.variable>": [...]} as JSON (the samples at every step).
"""
import json
import sys

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

log_output_level(CosimLogLevel.ERROR)
path, stop, step, names = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]
step_ns = round(step * 1e9)
n = round(stop / step)
ex = CosimExecution.from_ssp_file(path, step_size=step_ns)
obs = CosimObserver.create_time_series(buffer_size=n + 10)
ex.add_observer(obs)
slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
refs = {}
for name in names:
    inst, var = name.split(".", 1)
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(slaves[inst])}[var]
    refs[name] = (slaves[inst], vr)
    obs.start_time_series(slaves[inst], vr, CosimVariableType.REAL)
if not ex.simulate_until(n * step_ns):
    sys.exit("libcosim: simulate_until failed")
out = {}
for name, (idx, vr) in refs.items():
    t_ns, steps, values = obs.time_series_real_samples(idx, vr, from_step=0, sample_count=n + 1)
    out["time"] = [t * 1e-9 for t in t_ns]
    out[name] = list(values)
print(json.dumps(out))
