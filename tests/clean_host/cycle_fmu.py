"""Instantiate and free one extracted FMU many times with fmpy, as a plain fmpy host does.

    python cycle_fmu.py DIR N

Each cycle loads the FMU's binary, instantiates, initializes, makes one step, terminates and
frees (fmpy unloads the binary with the instance); an FMI 3.0 FMU through fmpy's FMI 3 API.  Prints {"cycles": {k: [len(sys.path),
resident set in kB]}} as JSON for k in 0 (before the first) and at 100, 200, ..., N.
"""
import json
import sys

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


folder, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(folder + "/modelDescription.xml")
marks = {0: [len(sys.path), rss_kb()]}
fmi3 = md.fmiVersion.startswith("3")
for k in range(1, n + 1):
    fmu = (FMU3Slave if fmi3 else FMU2Slave)(
        guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="cycle")
    fmu.instantiate()
    if not fmi3:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    fmu.terminate()
    fmu.freeInstance()  # fmpy also unloads the binary here
    if k % 100 == 0:
        marks[k] = [len(sys.path), rss_kb()]
print(json.dumps({"cycles": marks}))
