"""Extract one FMU into each folder given and simulate it there with fmpy, in this one process.

    python run_in_folders.py FMU.fmu DIR [DIR ...]

Each run sets u1 = 2 (the FMU is Sum, so y = 2 shows that the model ran).  Prints the folder on
stderr before each run (a crash then says where) and [{"dir": DIR, "y": [...]} or
{"dir": DIR, "error": "..."}, ...] as JSON on stdout.
"""
import json
import sys

from fmpy import extract, simulate_fmu

fmu, dirs = sys.argv[1], sys.argv[2:]
out = []
for folder in dirs:
    print(f"run_in_folders: {folder!r}", file=sys.stderr, flush=True)
    unzipped = extract(fmu, unzipdir=folder)
    try:
        res = simulate_fmu(unzipped, stop_time=0.003, step_size=1e-3, output=["y"],
                           start_values={"u1": 2.0})
        out.append({"dir": folder, "y": res["y"].tolist()})
    except Exception as exc:  # a refusal is a result here, a crash is not
        out.append({"dir": folder, "error": str(exc)})
print(json.dumps(out))
