"""Build and validate the pza-cosim FMUs.

The FMUs are exported with pythonfmu's ``FmuBuilder``; this module adds what a reproducible,
self-contained build needs:

* the model's module is packed together with the shared plumbing (``pza_fmu_src/slave.py``) and
  the numerical cores (``pza_fmu_src/core``), so an FMU needs only numpy and scipy from its host;
  the script pythonfmu runs is a generated two-line entry that imports the model class
  (``pza_fmu_src/entry.py`` gives the pythonfmu 0.7.0 reasons and the source check);
* the archive is re-written deterministically: entries sorted, a fixed timestamp and fixed
  permissions, and a GUID derived from the content (a UUID made from the SHA-256 of every entry
  but the GUID itself).  Two builds of the same sources give byte-identical files.
"""
from __future__ import annotations

import hashlib
import io
import re
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

SRC = Path(__file__).resolve().parent.parent / "pza_fmu_src"
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "fmus"

#: modelName -> FMU script in pza_fmu_src (one Fmi2Slave subclass per file)
CATALOGUE: Dict[str, str] = {
    "PiezoActuator": "fmu_piezo_actuator.py",
    "TransportDelay": "fmu_transport_delay.py",
    "PIDController": "fmu_pid_controller.py",
    "IMCController": "fmu_imc_controller.py",
    "MIMCController": "fmu_mimc_controller.py",
    "SmithPredictorMIMC": "fmu_smith_predictor_mimc.py",
    "SignalSource": "fmu_signal_source.py",
    "Sum": "fmu_sum.py",
}

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_GUID_RE = re.compile(rb'guid="[^"]*"')


class BuildError(RuntimeError):
    """An FMU could not be built."""


def available_models() -> List[str]:
    """The catalogue entries whose script exists in this source tree."""
    return [name for name, script in CATALOGUE.items() if (SRC / script).is_file()]


def _stage_package(dest: Path, scripts: Sequence[str] = ()) -> Path:
    """Copy the plumbing, the cores and the model modules ``scripts`` (not the other FMUs')
    into ``dest/pza_fmu_src``."""
    pkg = dest / "pza_fmu_src"
    pkg.mkdir(parents=True)
    for name in ("__init__.py", "slave.py", "entry.py", "plant_model.py", *scripts):
        shutil.copy2(SRC / name, pkg / name)
    shutil.copytree(SRC / "core", pkg / "core", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return pkg


#: the script pythonfmu evaluates at every instantiation: it imports the model class instead of
#: defining it (pza_fmu_src/entry.py says why)
_ENTRY_SCRIPT = '''"""FMU {model}: pythonfmu's entry script.  The model is {module}.{model}, packed in
resources/pza_fmu_src; this script only imports it (see pza_fmu_src/entry.py: pythonfmu 0.7.0
evaluates the script at every instantiation and would keep a copy of any class defined here).
"""
from pza_fmu_src.entry import bind

{model} = bind(globals(), "{module}", "{model}", "{digest}")
'''


def _write_entry_script(model: str, dest_dir: Path) -> Path:
    from pza_fmu_src.entry import source_digest

    script = CATALOGUE[model]
    path = Path(dest_dir) / script
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_ENTRY_SCRIPT.format(model=model, module=f"pza_fmu_src.{Path(script).stem}",
                                         digest=source_digest(SRC, script)), encoding="utf-8")
    return path


def _deterministic_repack(raw: Path, dest: Path) -> str:
    """Re-write the FMU archive ``raw`` to ``dest`` reproducibly; return the GUID."""
    with zipfile.ZipFile(raw) as zf:
        entries = {info.filename: zf.read(info) for info in zf.infolist() if not info.is_dir()}
    md = entries["modelDescription.xml"]
    digest = hashlib.sha256()
    for name in sorted(entries):
        data = entries[name]
        if name == "modelDescription.xml":
            data = _GUID_RE.sub(b'guid=""', data)
        digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"
    entries["modelDescription.xml"] = _GUID_RE.sub(f'guid="{guid}"'.encode(), md, count=1)
    tmp = dest.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.startswith("binaries/") else 0o644) << 16
            info.create_system = 3  # unix, whatever the build machine
            zf.writestr(info, entries[name])
    tmp.replace(dest)  # never leave a half-written FMU behind
    return guid


def build_fmu(model: str, out_dir: Path = DEFAULT_OUT) -> Path:
    """Build ``out_dir/<model>.fmu`` and return its path."""
    from pythonfmu import FmuBuilder

    if model not in CATALOGUE:
        raise BuildError(f"unknown FMU model '{model}': the catalogue has {', '.join(CATALOGUE)}")
    script = SRC / CATALOGUE[model]
    if not script.is_file():
        raise BuildError(f"FMU model '{model}': its source {script} does not exist")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pza_build_") as tmp:
        tmp = Path(tmp)
        pkg = _stage_package(tmp / "stage", [CATALOGUE[model]])
        entry = _write_entry_script(model, tmp / "entry")
        raw = FmuBuilder.build_FMU(entry, dest=tmp / "raw", project_files=[pkg],
                                   canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        dest = out_dir / f"{model}.fmu"
        _deterministic_repack(Path(raw), dest)
    return dest


def build_all(out_dir: Path = DEFAULT_OUT, models: Optional[Iterable[str]] = None,
              progress=None) -> List[Path]:
    """Build every FMU of the catalogue (or ``models``) into ``out_dir``."""
    models = list(models) if models else list(CATALOGUE)
    paths = []
    for model in models:
        paths.append(build_fmu(model, out_dir))
        if progress:
            progress(model)
    return paths


def validate(path: Path) -> List[str]:
    """The problems fmpy's validator finds in the FMU at ``path`` (empty when it is clean)."""
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such FMU file"]
    return list(validate_fmu(str(path)))
