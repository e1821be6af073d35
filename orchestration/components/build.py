"""Build and validate the pza-cosim FMUs.

The FMUs are exported with pythonfmu's ``FmuBuilder``; this module makes each of them
self-contained and portable (docs/fmus.md, docs/pythonfmu-workarounds.md):

* every FMU packs the whole source tree and pythonfmu's runtime as one package named after a
  digest of its content (:func:`package_name`), so that any set of these FMUs, of one version or
  of several, loads in one process, and none ever imports the checkout's ``pza_fmu_src``; the
  script pythonfmu runs is a generated entry that imports the model class from that package;
* on Linux the FMU's binary is a small native loader (``native/fmu_loader.c``, compiled here)
  that finds and starts a Python interpreter in hosts without one, and keeps pythonfmu's binary
  from corrupting the heap at the host's exit;
* the archive is re-written deterministically: entries sorted, a fixed timestamp and fixed
  permissions, and a GUID derived from the content.  Two builds of the same sources with the
  same compiler give byte-identical files.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from orchestration.components import catalogue as _catalogue
from orchestration.util.archive import write_deterministic_zip
from orchestration.util.paths import DEFAULT_FMU_DIR
from orchestration.util.archive import UnsafeArchiveError, check_archive

SRC = Path(__file__).resolve().parents[2] / "pza_fmu_src"
DEFAULT_OUT = DEFAULT_FMU_DIR

#: modelName -> FMU script in pza_fmu_src (one Fmi2Slave subclass per file), from the catalogue
#: model name -> its script in pza_fmu_src (from the catalogue's records)
SCRIPTS: Dict[str, str] = _catalogue.scripts()

#: the GUID of an FMI 2.0 modelDescription, the instantiationToken of an FMI 3.0 one
_GUID_RE = re.compile(rb'(guid|instantiationToken)="[^"]*"')
#: the GUID again, where the native loader reads the GUID a host must pass: the resources are
#: unpacked by every host (fmpy's simulate_fmu unpacks no modelDescription.xml), and the GUID,
#: derived from the archive's content (the loader's bytes too), cannot be compiled in
GUID_RESOURCE = "resources/fmu_guid.txt"
#: the FMI versions ``pza-cosim build --fmi`` builds
FMI_VERSIONS = (2, 3)
#: pythonfmu 0.7.0's API on pythonfmu3 (docs/fmus.md, "FMI 3.0"): packed into the FMI 3.0 FMUs
#: only, as their package's ``_pythonfmu``
FMI3_SHIM = "fmi3"


class BuildError(RuntimeError):
    """An FMU could not be built."""


def available_models() -> List[str]:
    """The catalogue entries whose script exists in this source tree."""
    return [name for name, script in SCRIPTS.items() if (SRC / script).is_file()]


#: pythonfmu's runtime modules, packed inside the package (the builder, the CSV and deploy
#: helpers and its binaries are not needed at run time)
_PYTHONFMU_SKIP = ("__main__.py", "csvbuilder.py", "deploy.py")
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc")


def package_files(src: Path = SRC) -> List[Path]:
    """Every source file of ``src`` that an FMU packs (and that its package name hashes); the
    FMI 3.0 shim (``src/fmi3``) is packed by the FMI 3.0 build only, as ``_pythonfmu``."""
    shim = Path(src) / FMI3_SHIM
    return sorted(p for p in Path(src).rglob("*.py") if "__pycache__" not in p.parts
                  and shim not in p.parents)


def _shim_files(src: Path = SRC) -> List[Path]:
    return sorted((Path(src) / FMI3_SHIM).glob("*.py"))


def _pythonfmu_files(fmi: int = 2) -> List[Path]:
    """pythonfmu's runtime modules (FMI 2.0) or pythonfmu3's (FMI 3.0)."""
    if fmi == 3:
        try:
            import pythonfmu3 as pythonfmu
        except ImportError:
            raise BuildError("the FMI 3.0 FMUs are built with pythonfmu3: "
                             "pip install 'pza-cosim[fmi3]' (or pythonfmu3==0.3.4)") from None
    else:
        import pythonfmu

    root = Path(pythonfmu.__file__).resolve().parent
    return sorted(p for p in root.glob("*.py") if p.name not in _PYTHONFMU_SKIP)


def package_name(model: str, extra: Sequence[Path] = (), src: Path = SRC, fmi: int = 2) -> str:
    """``pza_<model>_<digest>``: the name under which the FMU of ``model`` packs this tree.

    The digest covers every packed file (the model sources, the plumbing, the cores, the packed
    pythonfmu runtime and ``extra`` model scripts) and the model, so FMUs built from different
    sources never share a module name in one process, and two FMUs share their package only when
    they are the same model from the same sources (a host may delete an FMU's folder while its
    modules stay imported: the package of one FMU never serves another).  ``fmi=3``: the FMI 3.0
    FMU's package, which also packs the shim and pythonfmu3 (never the name of an FMI 2.0 one)."""
    digest = hashlib.sha256(model.encode() + b"\0")
    groups = [(src, package_files(src), ""), (None, _pythonfmu_files(fmi), "_pythonfmu/"),
              (None, list(extra), "_pythonfmu/")]
    if fmi == 3:
        digest.update(b"fmi3\0")
        groups[1] = (None, _pythonfmu_files(3), "_pythonfmu3/")
        groups.append((None, _shim_files(src), "_pythonfmu/"))
    for base, files, prefix in groups:
        for path in files:
            name = path.relative_to(base).as_posix() if base else prefix + path.name
            digest.update(name.encode() + b"\0" + hashlib.sha256(path.read_bytes()).digest())
    return f"pza_{model}_{digest.hexdigest()[:16]}"


def _stage_package(dest: Path, name: str, extra: Sequence[Path] = (), src: Path = SRC,
                   fmi: int = 2) -> Path:
    """Copy the source tree ``src`` (and ``extra`` model scripts) into ``dest/<name>``; pythonfmu's
    runtime is added at the repack (``_pythonfmu``), after the builder has inspected the class
    with the installed pythonfmu.  ``fmi=3``: the shim is ``_pythonfmu`` (over the installed
    pythonfmu3 at the build; over the packed ``_pythonfmu3``, added at the repack, in the FMU)."""
    pkg = Path(dest) / name
    root = Path(src).resolve()

    def ignore(folder, names):
        skipped = set(_IGNORE(folder, names))
        if Path(folder).resolve() == root:
            skipped.add(FMI3_SHIM)
        return skipped

    shutil.copytree(src, pkg, ignore=ignore)
    for script in extra:
        shutil.copy2(script, pkg / Path(script).name)
    if fmi == 3:
        (pkg / "_pythonfmu").mkdir()
        for path in _shim_files(src):
            shutil.copy2(path, pkg / "_pythonfmu" / path.name)
    return pkg


#: the script pythonfmu evaluates at every instantiation: it imports the model class instead of
#: defining it (docs/pythonfmu-workarounds.md).  pythonfmu evaluates it again with locals of
#: its own and walks the MRO of every class it finds there, leaking a list and two objects per
#: base (~1 kB per instantiation); that evaluation leaves no class in its locals, and the
#: class is found under the name "" of the module, where pythonfmu then looks (docs/fmus.md)
_ENTRY_SCRIPT = '''"""FMU {model}: pythonfmu's entry script; the model is {module}.{model}."""
from {package}.entry import bind

{model} = bind(globals(), "{module}", "{model}")
if locals() is not globals():  # pythonfmu's evaluation at an instantiation
    globals()[""] = {model}
    del {model}
'''


#: the FMI 3.0 entry script: pythonfmu3 imports it once per process; its builder and binary find
#: the class name by a line that starts with "class <Name>(...Fmi3Slave...):"
_ENTRY_SCRIPT_FMI3 = '''"""FMU {model}: pythonfmu3's entry script (FMI 3.0); the model is {module}.{model}.

pythonfmu3 finds the model class by the name on the first line of this pattern:
class {model}(Fmi3Slave):
"""
from {package}.entry import bind
from {package}._pythonfmu.model import fmi3_model

{model} = fmi3_model(bind(globals(), "{module}", "{model}"))
'''


def _write_entry_script(model: str, script: str, package: str, dest_dir: Path,
                        fmi: int = 2) -> Path:
    stem = Path(script).stem
    path = Path(dest_dir) / f"{stem}_{package.rsplit('_', 1)[1]}.py"
    path.parent.mkdir(parents=True, exist_ok=True)
    template = _ENTRY_SCRIPT_FMI3 if fmi == 3 else _ENTRY_SCRIPT
    path.write_text(template.format(model=model, module=f"{package}.{stem}",
                                    package=package), encoding="utf-8")
    return path


LOADER_SOURCE = Path(__file__).resolve().parent / "native" / "fmu_loader.c"
#: the FMI 3.0 loader: fmu_loader.c (which it includes) with the fmi3 API for pythonfmu3's binary
LOADER3_SOURCE = LOADER_SOURCE.with_name("fmu3_loader.c")
#: where each FMI version keeps its Linux binaries in the archive
LINUX_BINARIES = {2: "binaries/linux64/", 3: "binaries/x86_64-linux/"}
#: where pythonfmu's own binary goes beside the loader (the name fmu_loader.c looks for)
IMPLEMENTATION = "libpythonfmu-export.so"
_LOADERS: Dict[Tuple[str, str], bytes] = {}


def compile_loader(python: Optional[str] = None, fmi: int = 2) -> bytes:
    """The native loader (``orchestration/components/native/fmu_loader.c``) compiled for this machine.

    ``python``: the interpreter recorded as the FMU's first choice after ``PZA_FMU_PYTHON``
    (default: the one running the build; ``""`` records none).  ``fmi=3``: the FMI 3.0 loader
    (``fmu3_loader.c``, which includes ``fmu_loader.c``)."""
    import fmpy

    python = sys.executable if python is None else python
    source = LOADER3_SOURCE if fmi == 3 else LOADER_SOURCE
    key = (hashlib.sha256(LOADER_SOURCE.read_bytes()).hexdigest(),
           hashlib.sha256(source.read_bytes()).hexdigest(), python)
    if key not in _LOADERS:
        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if not cc:
            raise BuildError("the FMUs' native loader needs a C compiler: install gcc (Debian: "
                             "apt-get install gcc) or set CC")
        headers = Path(fmpy.__file__).resolve().parent / "c-code"
        with tempfile.TemporaryDirectory(prefix="pza_loader_") as tmp:
            out = Path(tmp) / "loader.so"
            literal = '"' + python.replace("\\", "\\\\").replace('"', '\\"') + '"'
            cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f"-I{headers}",
                   f"-DPZA_BUILD_PYTHON={literal}", str(source), "-o", str(out), "-ldl",
                   "-lpthread"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"compiling the FMUs' native loader failed ({' '.join(cmd)}):\n"
                                 f"{proc.stderr.strip()}")
            _LOADERS[key] = out.read_bytes()
    return _LOADERS[key]


def _repack(raw: Path, dest: Path, package: str, loader: Optional[bytes], fmi: int = 2) -> str:
    """Re-write pythonfmu's archive ``raw`` to ``dest`` as this project ships it; return the GUID.

    ``resources/pythonfmu`` (which would own the module name ``pythonfmu`` for the whole
    process) goes; pythonfmu's runtime is packed as ``resources/<package>/_pythonfmu``; on Linux
    the FMU's binary is the native loader, with pythonfmu's beside it.  ``fmi=3``: the same for
    pythonfmu3 (``resources/pythonfmu3`` goes, its runtime is ``<package>/_pythonfmu3``; the
    FMI 3.0 loader in ``binaries/x86_64-linux``, pythonfmu3's binary beside it)."""
    with zipfile.ZipFile(raw) as zf:
        entries = {info.filename: zf.read(info) for info in zf.infolist() if not info.is_dir()}
    runtime = "pythonfmu3" if fmi == 3 else "pythonfmu"
    entries = {name: data for name, data in entries.items()
               if not name.startswith(f"resources/{runtime}/")}
    for path in _pythonfmu_files(fmi):
        entries[f"resources/{package}/_{runtime}/{path.name}"] = path.read_bytes()
    if loader is not None:
        folder = LINUX_BINARIES[fmi]
        for name in [n for n in entries if n.startswith(folder) and n.endswith(".so")]:
            entries[folder + IMPLEMENTATION] = entries[name]
            entries[name] = loader
    return write_fmu(entries, dest)


def write_fmu(entries: Dict[str, bytes], dest: Path) -> str:
    """Write the FMU archive ``entries`` (name -> bytes) to ``dest`` reproducibly: entries
    sorted, fixed timestamps and permissions, and a GUID derived from the content (a UUID from
    the SHA-256 of every entry but the GUID itself, which is also written to
    :data:`GUID_RESOURCE` for the native loader).  Returns the GUID."""
    entries = dict(entries)
    entries.pop(GUID_RESOURCE, None)
    md = entries["modelDescription.xml"]
    digest = hashlib.sha256()
    for name in sorted(entries):
        data = entries[name]
        if name == "modelDescription.xml":
            data = _GUID_RE.sub(rb'\1=""', data)
        digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"
    entries["modelDescription.xml"] = _GUID_RE.sub(rb'\1="' + guid.encode() + b'"', md, count=1)
    entries[GUID_RESOURCE] = guid.encode()
    # the one deterministic zip writer (a temporary name of its own beside dest, renamed into
    # place: never a half-written FMU, and two processes building the same FMU, pytest-xdist
    # workers, never write into one file)
    write_deterministic_zip(dest, entries,
                            mode=lambda name: 0o755 if name.startswith("binaries/") else 0o644)
    return guid


def build_script(script: Path, model: str, out_dir: Path = DEFAULT_OUT, *,
                 extra: bool = False, python: Optional[str] = None, src: Path = SRC,
                 fmi: int = 2) -> Path:
    """Build ``out_dir/<model>.fmu`` from the model class ``model`` of ``script``.

    Parameters
    ----------
    script : path
        A ``fmu_*.py`` module of ``pza_fmu_src`` (``extra=False``) or, with ``extra=True``, a
        model module outside it that is packed into the package beside the others (it imports
        the plumbing relatively: ``from .slave import PzaSlave``).
    model : str
        The name of the ``Fmi2Slave`` subclass in ``script`` (the FMU's modelName).
    python : str, optional
        The interpreter the native loader tries first (see :func:`compile_loader`).
    src : path, optional
        The source tree to pack (default: this checkout's ``pza_fmu_src``).
    fmi : 2 or 3
        The FMI version: 2.0 with pythonfmu, 3.0 with pythonfmu3 (from the same sources).

    Returns
    -------
    Path
        The FMU file.
    """
    if fmi not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi!r}: the FMUs are built as FMI 2 or 3")
    if fmi == 3:
        _pythonfmu_files(3)  # a clear error when pythonfmu3 is missing
        from pythonfmu3 import FmuBuilder
        options = dict(canGetAndSetFMUState=True, canSerializeFMUState=True,
                       canHandleVariableCommunicationStepSize=True)
    else:
        from pythonfmu import FmuBuilder
        options = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)

    script = Path(script)
    extras = [script] if extra else []
    src = Path(src)
    package = package_name(model, extras, src, fmi)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loader = compile_loader(python, fmi) if sys.platform.startswith("linux") else None
    with tempfile.TemporaryDirectory(prefix="pza_build_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        pkg = _stage_package(stage, package, extras, src, fmi)
        entry = _write_entry_script(model, script.name, package, tmp / "entry", fmi)
        ours = lambda name: name in (package, entry.stem) or name.startswith(package + ".")
        # the builder imports the entry, the entry the staged package (with the installed
        # pythonfmu, which the builder checks the class against): an FMU of the same sources
        # that this process runs has the package imported already, with its packed pythonfmu
        loaded = {name: sys.modules.pop(name) for name in list(sys.modules) if ours(name)}
        path0 = list(sys.path)
        sys.path.insert(0, str(stage))
        try:
            raw = FmuBuilder.build_FMU(entry, dest=tmp / "raw", project_files=[pkg], **options)
        finally:
            sys.path[:] = path0  # (the builder leaves its own entries too)
            for name in [name for name in sys.modules if ours(name)]:
                del sys.modules[name]
            sys.modules.update(loaded)
        dest = out_dir / f"{model}.fmu"
        _repack(Path(raw), dest, package, loader, fmi)
    return dest


def fmi_out_dir(out_dir: Path, fmi: int) -> Path:
    """Where the FMUs of FMI version ``fmi`` go under ``out_dir``: the folder itself for FMI 2.0,
    its ``fmi3/`` for FMI 3.0 (the same model names)."""
    return Path(out_dir) if fmi == 2 else Path(out_dir) / f"fmi{fmi}"


def parse_fmi_versions(text: str) -> List[int]:
    """``"2"``, ``"3"``, ``"2,3"`` -> the FMI versions (BuildError on anything else)."""
    try:
        versions = [int(part) for part in str(text).split(",") if part.strip()]
    except ValueError:
        versions = []
    if not versions or any(v not in FMI_VERSIONS for v in versions):
        raise BuildError(f"--fmi {text!r}: give 2, 3 or 2,3")
    return sorted(set(versions))


def build_fmu(model: str, out_dir: Path = DEFAULT_OUT, python: Optional[str] = None,
              fmi: int = 2) -> Path:
    """Build ``out_dir/<model>.fmu`` (a model of the catalogue) and return its path; ``fmi=3``
    builds the FMI 3.0 FMU (into ``out_dir`` as given: see :func:`fmi_out_dir`)."""
    if model not in SCRIPTS:
        raise BuildError(f"unknown FMU model '{model}': the catalogue has {', '.join(SCRIPTS)}")
    script = SRC / SCRIPTS[model]
    if not script.is_file():
        raise BuildError(f"FMU model '{model}': its source {script} does not exist")
    return build_script(script, model, out_dir, python=python, fmi=fmi)


def build_all(out_dir: Path = DEFAULT_OUT, models: Optional[Iterable[str]] = None,
              progress=None, fmi: int = 2) -> List[Path]:
    """Build every FMU of the catalogue (or ``models``) into ``out_dir``."""
    models = list(models) if models else list(SCRIPTS)
    paths = []
    for model in models:
        paths.append(build_fmu(model, out_dir, fmi=fmi))
        if progress:
            progress(model)
    return paths


def validate(path: Path) -> List[str]:
    """The problems fmpy's validator finds in the FMU at ``path`` (empty when it is clean)."""
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such FMU file"]
    try:  # an FMU that pza-cosim would refuse to extract is not valid (zip bombs)
        check_archive(path)
    except UnsafeArchiveError as exc:
        return [str(exc)]
    return list(validate_fmu(str(path)))
