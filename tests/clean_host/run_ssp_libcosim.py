"""Run SSP archives in libcosim (its own SSP parser, parameter handling and fixed-step master).

    python run_ssp_libcosim.py JOBS.json

JOBS.json: [{"ssp": path, "stop": s, "step": s, "names": ["instance.variable", ...]}, ...],
all run one after the other in this process.  Prints a JSON list with, per job,
{"time": [...], "<instance.variable>": [...], "wall": seconds} (the samples at every step).
"""
import sys

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

from _jobs import main


def run(path, stop, step, names):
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
        sys.exit(f"libcosim: simulate_until failed for {path}")
    out = {}
    for name, (idx, vr) in refs.items():
        t_ns, steps, values = obs.time_series_real_samples(idx, vr, from_step=0,
                                                           sample_count=n + 1)
        out["time"] = [t * 1e-9 for t in t_ns]
        out[name] = list(values)
    return out


log_output_level(CosimLogLevel.ERROR)

if __name__ == "__main__":
    main(run)
