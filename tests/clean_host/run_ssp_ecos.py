"""Run SSP archives in ecos (the ``ecospy`` package: its own SSP reader and fixed-step master).

    python run_ssp_ecos.py JOBS.json

JOBS.json as for run_ssp_libcosim.py.  The archives name every component's parameter set
"parameters", which ecos applies to the whole system when asked to.  Prints a JSON list with,
per job, {"time": [...], "<instance.variable>": [...], "wall": seconds} (after init, then after every step).
"""

from ecospy import EcosSimulation

from _jobs import main


def run(path, stop, step, names):
    sim = EcosSimulation(step_size=step, ssp_path=path)
    sim.init(parameter_set="parameters")
    out = {"time": [], **{n: [] for n in names}}
    ids = {n: n.replace(".", "::", 1) for n in names}

    def sample(t):
        out["time"].append(t)
        for n in names:
            out[n].append(sim.get_real(ids[n]))

    sample(0.0)
    for k in range(round(stop / step)):
        sim.step()
        sample((k + 1) * step)
    sim.terminate()
    sim.free()
    return out


if __name__ == "__main__":
    main(run)
