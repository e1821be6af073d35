"""A minimal fixed-step master on fmpy for an SSP archive, written as a user of FMPy would.

    python run_ssp_fmpy.py JOBS.json

JOBS.json: [{"ssp": path, "stop": s, "step": s, "names": ["instance.variable", ...]}, ...],
all run one after the other in this process.

It reads SystemStructure.ssd with ElementTree (components, inline parameter sets, connections
with linear transformations), instantiates every FMU with fmpy, and steps them with libcosim's
convention: every connection is transferred once per step, from the outputs read right after
the step to the inputs of the next (in initialization mode, the transfers are repeated once per
component so that start values reach the end of every chain).  Prints a JSON list with, per
job, {"time": [...], "<instance.variable>": [...], "wall": seconds}.  FMI 3.0 components are
driven through fmpy's FMU3Slave under the FMI 2.0 names (``_FMU3``).
"""
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from _jobs import main

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}


class _FMU3(FMU3Slave):
    """An FMI 3.0 component under the FMI 2.0 calls used below (Float64/Int32 for Real/Integer;
    the start time goes to fmi3EnterInitializationMode)."""

    def setupExperiment(self, startTime=0.0):
        self._start = startTime

    def enterInitializationMode(self):
        super().enterInitializationMode(startTime=self._start)

    def setReal(self, vr, values):
        self.setFloat64(vr, values)

    def getReal(self, vr):
        return self.getFloat64(vr)

    def setInteger(self, vr, values):
        self.setInt32(vr, values)


def run(path, stop, step, names):
    work = Path(tempfile.mkdtemp(prefix="minimal_master_"))
    try:
        with zipfile.ZipFile(path) as zf:
            zf.extractall(work)
        root = ET.parse(work / "SystemStructure.ssd").getroot()
        system = root.find("ssd:System", NS)
        slaves, mds, params = {}, {}, {}
        for comp in system.find("ssd:Elements", NS).findall("ssd:Component", NS):
            name = comp.get("name")
            md = read_model_description(str(work / comp.get("source")))
            unzip = extract(str(work / comp.get("source")))
            cls = _FMU3 if md.fmiVersion.startswith("3") else FMU2Slave
            slave = cls(guid=md.guid, unzipDirectory=unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            slave.instantiate(loggingOn=True)
            slaves[name], mds[name] = slave, {v.name: v for v in md.modelVariables}
            params[name] = {}
            for p in comp.findall(".//ssv:Parameter", NS):
                for typ in ("Real", "Integer", "Boolean"):
                    value = p.find(f"ssv:{typ}", NS)
                    if value is not None:
                        params[name][p.get("name")] = (typ, value.get("value"))
        conns = []
        for c in system.find("ssd:Connections", NS).findall("ssd:Connection", NS):
            lt = c.find("ssc:LinearTransformation", NS)
            factor, offset = (float(lt.get("factor", 1)), float(lt.get("offset", 0))) if lt is not None else (1.0, 0.0)
            src = mds[c.get("startElement")][c.get("startConnector")].valueReference
            dst = mds[c.get("endElement")][c.get("endConnector")].valueReference
            conns.append((c.get("startElement"), src, c.get("endElement"), dst, factor, offset))

        def transfer():
            values = [slaves[s].getReal([vs])[0] for s, vs, *_ in conns]
            for (s, vs, d, vd, f, o), v in zip(conns, values):
                slaves[d].setReal([vd], [f * v + o])

        for name, slave in slaves.items():
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            for pname, (typ, value) in params[name].items():
                vr = [mds[name][pname].valueReference]
                if typ == "Real":
                    slave.setReal(vr, [float(value)])
                elif typ == "Integer":
                    slave.setInteger(vr, [int(value)])
                else:
                    slave.setBoolean(vr, [value in ("true", "1")])
        for _ in slaves:
            transfer()
        for slave in slaves.values():
            slave.exitInitializationMode()
        probes = [(n, n.split(".", 1)[0], mds[n.split(".", 1)[0]][n.split(".", 1)[1]].valueReference)
                  for n in names]
        out = {"time": [], **{n: [] for n in names}}

        def sample(t):
            out["time"].append(t)
            for n, inst, vr in probes:
                out[n].append(slaves[inst].getReal([vr])[0])

        sample(0.0)
        steps = round(stop / step)
        for k in range(steps):
            for slave in slaves.values():
                slave.doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
            sample((k + 1) * step)
            transfer()
        for slave in slaves.values():
            slave.terminate()
            slave.freeInstance()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


if __name__ == "__main__":
    main(run)
