"""Build the wmr-cosim FMUs with pythonfmu: ``python -m wmr_cosim.fmus.build [--out DIR] [NAME ...]``.

``--fmi-version 3`` builds the same blocks as FMI 3.0 co-simulation FMUs with pythonfmu3 instead
(into ``build/fmus3`` by default): the slave script is ``SCRIPT_TEMPLATE3`` (the class statement
pythonfmu3 looks for, over ``fmus/fmi3_base.py``), the bundle also holds ``fmi3_base.py`` and
pythonfmu's Python modules (the slave classes' variables), everything else below is the same.

``REGISTRY`` maps each FMU name to the module in ``fmus/`` that defines the slave class of
that name; adding an FMU is one entry there. Every FMU bundles, under ``resources/``:

- ``wmrfmu_<Name>_<hash>/``: a package holding ``fmus/base.py``, the FMU's slave module and a
  copy of the ``components/`` package (its relative imports keep working). pythonfmu imports
  every FMU's code into one shared interpreter by module name (PythonFMU #228), so the name
  is unique per FMU *and* per source digest ``<hash>``: two different FMUs, or one FMU built
  from different sources, never share a module. (Sharing one package between FMUs breaks
  when the host deletes the first FMU's unpacked folder: the package's later submodule imports
  look there.) Everything in the package is imported when the script is, nothing lazily later
  (scikit-fuzzy, outside it, only for a fuzzy table of non-default parameters). The IAFC
  and InertiaEstimator packages also hold ``fuzzy_tables/``, the fuzzy IN table of the default
  parameters computed at build time (``controller_fmu.PRECOMPUTED``): without it each start
  computes the table, about 0.15 s;
- ``wmrfmu_<Name>_<hash>_fmu.py``: the generated slave script that pythonfmu loads;
- ``requirements.txt``: the Python packages this FMU imports at run time, for ``pythonfmu
  deploy -f <Name>.fmu`` (which pip-installs them into the Python running ``pythonfmu``). Written
  from the slave class's ``requires`` and ``base.REQUIREMENTS`` (the lower bounds the project
  tests), so it lists what the FMU really imports, measured by ``tests/fmus/test_requirements.py``:
  ``numpy``, for every FMU (the fuzzy ones compute the IN table of non-default IN_min/IN_max
  with numpy alone; scikit-fuzzy is the project's reference, never an FMU's). Every instantiation checks that each of them can be found (nothing is
  imported) and otherwise fails (fmi2Instantiate returns NULL) with one line naming the module,
  the Python lacking it and the fix, on stderr and to the host's logger (``base.check_requirements``);
- ``__pycache__/*.<tag>.pyc`` beside every Python file: its bytecode for the building
  interpreter (``<tag>`` such as ``cpython-311``), validated against the source's hash (PEP 552
  checked-hash pycs). A host running that Python version imports without compiling (about
  0.04 s of a run's start for the four FMUs of the paper's loop); other versions ignore them.

Taking an FMU to another Python (one with only fmpy, say): numpy-only FMUs run as they are
(fmpy itself depends on numpy); for the fuzzy ones, or to be sure, run ``pythonfmu deploy -f
<Name>.fmu`` with the Python that will host the FMU (``<python> -m pip install pythonfmu``
first: deploy installs into the Python that runs it, ``sys.executable``). A missing module then
stops the FMU at instantiation with the command to run instead of NaN outputs later.
``tests/fmus/fmpy_only_check.py FMU_DIR`` checks exactly that in a fresh venv holding only fmpy and
pythonfmu, and that every FMU there gives the project's results to 1e-12.

The build is reproducible: the same sources (and pythonfmu, Python and options) give the same
bytes (:func:`_make_reproducible`: the GUID a UUID 5 of the FMU name and the source digest, no
``generationDateAndTime``, every member in name order with the time stamp 1980-01-01 00:00 and
fixed permissions), so a study's run ids, which hash the FMUs' bytes, survive a rebuild
(``wmr-cosim examples``, a fresh checkout, another build folder).

The build is idempotent: beside each ``<Name>.fmu`` a ``<Name>.fmu.stamp`` records the source
digest and the FMU's own digest; an FMU whose stamp matches is not rebuilt. A freshly built FMU is
read back through the project's FMU reader (:func:`wmr_cosim.fmi.read_fmu`) and checked against what
the build meant before it replaces the old one.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# Where wmr_cosim.components lives: components/ in a checkout, wmr_cosim/components in a wheel.
COMPONENTS = Path(importlib.util.find_spec("wmr_cosim.components").origin).parent
DEFAULT_OUT = Path("build") / "fmus"
#: where ``--fmi-version 3`` builds by default: never into the FMI 2.0 folder
DEFAULT_OUT3 = Path("build") / "fmus3"
FMI_VERSIONS = (2, 3)


def default_out(fmi_version: int = 2) -> Path:
    """The default output folder of the FMUs of ``fmi_version``."""
    return DEFAULT_OUT3 if fmi_version == 3 else DEFAULT_OUT

#: FMU name -> module of fmus/ defining the slave class of the same name.
REGISTRY: dict[str, str] = {
    "WmrPlant": "plant_fmu",
    "Trajectory": "trajectory_fmu",
    "Disturbance": "disturbance_fmu",
    "IafcController": "controller_fmu",
    "AfcController": "controller_fmu",
    "FlController": "controller_fmu",
    "RacController": "controller_fmu",
    "DobController": "controller_fmu",
    "Rac": "controller_fmu",
    "InertiaEstimator": "controller_fmu",
    "Afc": "controller_fmu",
    "RemotePlant": "remote_plant_fmu",
}

#: pythonfmu model options (the CLI's --handle-state, --serialize-state; Python is needed).
BUILD_OPTIONS = {
    "needsExecutionTool": True,
    "canHandleVariableCommunicationStepSize": True,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
}

_EXIT_FIX = '''# pythonfmu 0.7.0's library destroys its static std::shared_ptr<PyState> at process exit and then
# resets it again from its __attribute__((destructor)) function, releasing the freed control
# block a second time: heap corruption, "free(): corrupted unsorted chunks" (docs/interop.md).
# Exit handlers run last registered first, so registering the library's own reset,
# finalizePythonInterpreter(), now (after the library was loaded) empties the shared_ptr before
# either runs. For every loaded pythonfmu library (binaries/{binaries}/*.so exporting it), once per
# process; it is made RTLD_NODELETE (it is already: GNU unique symbols) so the handler stays valid.
def _register_exit_fix(ct=_ctypes):
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return  # Windows calls DllMain (the reset) before the static destructors
    done = ct.__dict__.setdefault("_pythonfmu_exit_fix_libraries", set())  # one set per process
    # The loaded libraries from /proc/self/maps, not dl_iterate_phdr with a Python callback: that
    # runs Python (which may hand the GIL to another thread) while holding the loader's lock, and a
    # thread of a native host instantiating another FMU then waits for that lock holding the GIL
    # (a deadlock seen in tests/interop/test_native_threads.py, 3 threads). CDLL: no call below
    # holds the GIL while it waits for the loader's lock.
    libc = ct.CDLL(None)
    dl = libc if hasattr(libc, "dlopen") else ct.CDLL("libdl.so.2")
    dl.dlopen.restype = dl.dlsym.restype = ct.c_void_p
    dl.dlopen.argtypes, dl.dlsym.argtypes = (ct.c_char_p, ct.c_int), (ct.c_void_p, ct.c_char_p)
    dl.dlclose.argtypes = (ct.c_void_p,)
    libc.__cxa_atexit.argtypes = (ct.c_void_p, ct.c_void_p, ct.c_void_p)
    names = []
    with open("/proc/self/maps", "rb") as maps:
        for line in maps:
            fields = line.split(None, 5)
            name = fields[5].rstrip() if len(fields) == 6 else b""
            if name.startswith(b"/") and name not in names:
                names.append(name)
    for name in names:
        if not name or name in done or b"/binaries/{binaries}/" not in name:
            continue
        handle = dl.dlopen(name, os.RTLD_LAZY | os.RTLD_NOLOAD)
        reset = handle and dl.dlsym(handle, b"finalizePythonInterpreter")
        if reset and dl.dlopen(name, os.RTLD_LAZY | os.RTLD_NOLOAD | os.RTLD_NODELETE):
            libc.__cxa_atexit(reset, None, None)
            done.add(name)
        elif handle:
            dl.dlclose(handle)


try:
    _register_exit_fix()
except Exception:  # never let the work-around break fmi2Instantiate
    pass

'''

SCRIPT_TEMPLATE = '''"""Slave script of the {name} FMU, generated by wmr-cosim fmus/build.py.

pythonfmu imports this module by name; the code is in the bundled package {package}.
"""
# pythonfmu 0.7.0 re-executes this file with this module's globals at every fmi2Instantiate and
# then releases a reference to the globals dict that it never owned (Py_DECREF of the borrowed
# PyModule_GetDict result). Each execution adds that reference back, so the dict is neither
# freed after a few instances nor collected by the cyclic GC. (A reference held by a Python
# container would not do: the GC subtracts those and would still see a negative count.)
import ctypes as _ctypes  # noqa: E402

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))


''' + _EXIT_FIX.replace("{binaries}", "linux64") + '''from {package}.{module} import {name}  # noqa: E402,F401


# pythonfmu 0.7.0 wraps every FMI call in PyGILState_Ensure/Release: on a thread without a Python
# thread state of its own (every thread of a native host) that creates and deletes one per call,
# about 30 us. The slave's FMI methods keep one per such thread instead, from its first call on
# (fmus/thread_states.py; a no-op on Python threads, e.g. under fmpy; docs/interop.md).
try:
    from {package}.thread_states import install as _keep_thread_states  # noqa: E402

    _keep_thread_states({name})
except Exception:  # never let it break fmi2Instantiate: without it the FMU is only slower
    pass
'''

#: The slave script of an FMI 3.0 FMU (pythonfmu3): the class statement pythonfmu3 looks for
#: (``class <Name>(... Fmi3Slave ...):`` in the script itself) over the FMI 2.0 slave class
#: (fmus/fmi3_base.py). pythonfmu3 imports the script as a module (no re-execution, no borrowed
#: reference: 0.7.0's work-around is not needed); its library has 0.7.0's exit order, so the exit
#: fix is the same, for the library under binaries/x86_64-linux.
SCRIPT_TEMPLATE3 = '''"""Slave script of the {name} FMU (FMI 3.0), generated by wmr-cosim fmus/build.py.

pythonfmu3 imports this module by name; the code is in the bundled package {package}.
"""
import ctypes as _ctypes  # noqa: E402


''' + _EXIT_FIX.replace("{binaries}", "x86_64-linux") + '''from pythonfmu3 import Fmi3Slave  # noqa: E402

from {package}.base import missing_modules  # noqa: E402 (standard library and pythonfmu only)
from {package}.fmi3_base import Fmi3Block, unavailable_block  # noqa: E402

# pythonfmu3 0.3.4 crashes the host on an import error here: a missing requirement (or a broken
# install) makes the class one whose instantiation fails with the one-line message instead.
_REQUIRES = {requires!r}
try:
    if missing_modules(_REQUIRES):
        raise ImportError("missing requirements")
    from {package}.{module} import {name} as _Block  # noqa: E402
except ImportError as _error:
    _Block = unavailable_block("{name}", _REQUIRES, _error)


class {name}(Fmi3Block, _Block, Fmi3Slave):
    """The {name} block as FMI 3.0 (fmus/fmi3_base.py)."""


# pythonfmu 0.7.0 wraps every FMI call in PyGILState_Ensure/Release: on a thread without a Python
# thread state of its own (every thread of a native host) that creates and deletes one per call,
# about 30 us. The slave's FMI methods keep one per such thread instead, from its first call on
# (fmus/thread_states.py; a no-op on Python threads, e.g. under fmpy; docs/interop.md).
try:
    from {package}.thread_states import install as _keep_thread_states  # noqa: E402

    _keep_thread_states({name})
except Exception:  # never let it break fmi2Instantiate: without it the FMU is only slower
    pass
'''


def _source_files() -> list[tuple[str, Path]]:
    """(archive name, path) of every bundled source, in a stable order."""
    files = []
    for base, prefix in ((HERE, ""), (COMPONENTS, "components/")):
        for p in sorted(base.rglob("*.py")):
            if "__pycache__" not in p.parts:
                files.append((prefix + p.relative_to(base).as_posix(), p))
    return files


def fmu_requires(name: str) -> tuple[str, ...]:
    """The modules FMU ``name`` imports at run time: its slave class's ``requires``."""
    module = importlib.import_module(f"wmr_cosim.fmus.{REGISTRY[name]}")
    return tuple(getattr(module, name).requires)


def requirements_txt(name: str, fmi_version: int = 2) -> str:
    """The resources/requirements.txt of FMU ``name`` (pip syntax; comments say why)."""
    from wmr_cosim.fmus.base import REQUIREMENT_NOTES, REQUIREMENTS

    tool = "pythonfmu3" if fmi_version == 3 else "pythonfmu"
    lines = [f"# The Python packages the {name} FMU imports at run time (wmr-cosim fmus/build.py).",
             f"# Install them into the Python that runs the FMU: {tool} deploy -f {name}.fmu",
             "# (or pip install -r this file). The FMU checks them at every instantiation."]
    for module in fmu_requires(name):
        note = REQUIREMENT_NOTES.get(module)
        lines.append(REQUIREMENTS[module] + (f"  # {note}" if note else ""))
    return "\n".join(lines) + "\n"


def _options(fmi_version: int) -> dict:
    if fmi_version == 3:
        from wmr_cosim.fmus.fmi3_base import BUILD_OPTIONS3

        return BUILD_OPTIONS3
    return BUILD_OPTIONS


def source_digest(fmi_version: int = 2) -> str:
    """Digest of everything an FMU is built from: sources (the requirements are declared in
    them), pythonfmu (and pythonfmu3 for FMI 3.0), options."""
    import pythonfmu

    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n".encode())
    if fmi_version == 3:
        import pythonfmu3

        h.update(f"FMI 3.0, pythonfmu3 {pythonfmu3.__version__}\n".encode())
    h.update(json.dumps(_options(fmi_version), sort_keys=True).encode())
    h.update(json.dumps(REGISTRY, sort_keys=True).encode())
    for name, path in _source_files():
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _up_to_date(fmu: Path, stamp: Path, digest: str) -> bool:
    try:
        recorded = json.loads(stamp.read_text())
        return recorded.get("sources") == digest and recorded.get("fmu") == _file_digest(fmu)
    except (OSError, ValueError):
        return False


def _stage(stage: Path, name: str, digest: str, fmi_version: int = 2) -> str:
    """Write the bundle package of FMU ``name`` into ``stage``; returns the package name."""
    package = f"wmrfmu_{name}_{digest[:12]}"
    keep = {"__init__.py", "base.py", "thread_states.py", REGISTRY[name] + ".py"}
    if fmi_version == 3:
        keep.add("fmi3_base.py")
    for arcname, path in _source_files():
        if arcname.startswith("components/") or arcname in keep:
            dest = stage / package / arcname
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, dest)
    if REGISTRY[name] == "controller_fmu":
        from wmr_cosim.fmus.controller_fmu import PRECOMPUTED  # the repository's copy of the same sources

        if name in PRECOMPUTED:
            PRECOMPUTED[name](stage / package)
    return package


def _pythonfmu_sources(stage: Path) -> Path:
    """pythonfmu's Python modules (not its binaries), for an FMI 3.0 FMU: the slave classes'
    description (fmus/base.py) is pythonfmu's variables, which pythonfmu3 does not bundle."""
    import pythonfmu

    dest = stage / "pythonfmu_sources" / "pythonfmu"
    if not dest.is_dir():
        dest.mkdir(parents=True)
        for p in sorted(Path(pythonfmu.__file__).parent.glob("*.py")):
            shutil.copy2(p, dest / p.name)
    return dest


def _build_one(name: str, out_dir: Path, stage: Path, digest: str, fmi_version: int = 2) -> Path:
    if fmi_version == 3:
        from pythonfmu3.builder import FmuBuilder
    else:
        from pythonfmu.builder import FmuBuilder

    package = _stage(stage, name, digest, fmi_version)
    script = stage / "scripts" / name / f"{package}_fmu.py"
    script.parent.mkdir(parents=True, exist_ok=True)
    template = SCRIPT_TEMPLATE3 if fmi_version == 3 else SCRIPT_TEMPLATE
    script.write_text(template.format(name=name, package=package, module=REGISTRY[name],
                                      requires=fmu_requires(name)))
    extra = [_pythonfmu_sources(stage)] if fmi_version == 3 else []
    requirements = stage / "requirements" / name / "requirements.txt"
    requirements.parent.mkdir(parents=True, exist_ok=True)
    requirements.write_text(requirements_txt(name, fmi_version))
    tmp_dest = out_dir / f".{name}.tmp{os.getpid()}.fmu"  # must end in .fmu: a file name
    # pythonfmu imports the script to find the class: the package must be importable.
    sys.path.insert(0, str(stage))
    try:
        files = [stage / package, requirements, *extra]
        if fmi_version == 3:  # pythonfmu3 takes a folder and writes <Name>.fmu into it
            built = FmuBuilder.build_FMU(script, dest=stage / "fmus3" / name, project_files=files,
                                         **_options(fmi_version))
            shutil.move(str(built), str(tmp_dest))
        else:
            FmuBuilder.build_FMU(script, dest=tmp_dest, project_files=files, **_options(fmi_version))
    finally:
        while str(stage) in sys.path:
            sys.path.remove(str(stage))
        while str(script.parent) in sys.path:  # FmuBuilder inserts it and leaves it there
            sys.path.remove(str(script.parent))
        _forget_modules(package)
    _add_bytecode(tmp_dest)
    _make_reproducible(tmp_dest, name, digest)
    try:
        _check_built(tmp_dest, name, fmi_version)
    except BaseException:
        tmp_dest.unlink(missing_ok=True)
        raise
    fmu = out_dir / f"{name}.fmu"
    os.replace(tmp_dest, fmu)  # atomic: a reader never sees half an FMU
    return fmu


def _check_built(fmu: Path, name: str, fmi_version: int = 2) -> None:
    """Read the FMU just built back through :func:`wmr_cosim.fmi.read_fmu` (every check a system
    file's FMU gets: archive, FMI kind, this platform's binary, fmpy's parse) and check that it is
    what the build meant: FMU ``name``, made by pythonfmu (the master keeps the GIL for those),
    with the options of ``BUILD_OPTIONS`` and a definition of every unit it uses (a few ms)."""
    from wmr_cosim.errors import UserError
    from wmr_cosim.fmi import read_fmu

    md = read_fmu(fmu, f"wmr-cosim build {name}").model_description
    cs = md.coSimulation
    wrong = [f"{what} {value!r}" for what, value in (("model name", md.modelName),
                                                    ("model identifier", cs.modelIdentifier))
             if value != name]
    tool = "PythonFMU3" if fmi_version == 3 else "PythonFMU"
    if not (md.generationTool or "").startswith(tool):
        wrong.append(f"generation tool {md.generationTool!r}")
    if md.fmiVersion != f"{fmi_version}.0":
        wrong.append(f"fmiVersion {md.fmiVersion!r}")
    # fmpy spells both versions' options as FMI 2.0 does (canGetAndSetFMUstate)
    wrong += [f"{option} = {getattr(cs, option.replace('FMUState', 'FMUstate'))!r}"
              for option, value in _options(fmi_version).items()
              if getattr(cs, option.replace("FMUState", "FMUstate")) != value]
    undefined = sorted({v.unit for v in md.modelVariables if v.unit} - {u.name for u in md.unitDefinitions})
    if undefined:
        wrong.append(f"no definition of the units {', '.join(undefined)}")
    if wrong:
        raise UserError(f"wmr-cosim build {name}: the built FMU is not the one meant ({'; '.join(wrong)}); "
                        f"check that pythonfmu is the tested version (0.7.0"
                        f"{'; pythonfmu3 0.3.4' if fmi_version == 3 else ''})")


def _add_bytecode(fmu: Path) -> None:
    """Append a checked-hash .pyc of every .py under resources/ to the FMU archive."""
    import importlib.util
    import py_compile
    import zipfile

    with tempfile.TemporaryDirectory(prefix="wmrfmu_pyc_") as tmp:
        with zipfile.ZipFile(fmu, "a", compression=zipfile.ZIP_DEFLATED) as z:
            names = set(z.namelist())
            for member in sorted(names):
                if not (member.startswith("resources/") and member.endswith(".py")):
                    continue
                source = Path(tmp) / member
                source.parent.mkdir(parents=True, exist_ok=True)
                source.write_bytes(z.read(member))
                cached = Path(importlib.util.cache_from_source(str(source)))
                # dfile: the member's name, not the temporary folder's, is in the bytecode (the
                # import fixes co_filename to the real path anyway): same sources, same bytes.
                py_compile.compile(str(source), cfile=str(cached), dfile=member, doraise=True,
                                   invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
                arcname = cached.relative_to(tmp).as_posix()
                if arcname not in names:
                    z.write(cached, arcname)


#: The time stamp of every member of a built FMU (the zip format's earliest).
ZIP_DATE_TIME = (1980, 1, 1, 0, 0, 0)


def fmu_guid(name: str, digest: str) -> str:
    """The GUID of FMU ``name`` built from sources of ``digest``: the same sources give the same
    GUID (a UUID 5), other sources another."""
    import uuid

    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"https://wmr-cosim/fmus/{name}/{digest}"))


def _make_reproducible(fmu: Path, name: str, digest: str) -> None:
    """Rewrite ``fmu`` so that the same sources give the same bytes: the GUID from the source
    digest (:func:`fmu_guid`), no generationDateAndTime, members in name order with a fixed time
    stamp (:data:`ZIP_DATE_TIME`), permissions and compression."""
    import re
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    xml = members["modelDescription.xml"].decode("utf-8")
    # FMI 2.0's guid, FMI 3.0's instantiationToken
    xml = re.sub(r'\b(guid|instantiationToken)="[^"]*"', lambda m: f'{m.group(1)}="{fmu_guid(name, digest)}"',
                 xml, count=1)
    members["modelDescription.xml"] = re.sub(r'\s+generationDateAndTime="[^"]*"', "", xml, count=1).encode("utf-8")
    tmp = fmu.with_name(fmu.name + ".zip")
    with zipfile.ZipFile(tmp, "w") as z:
        for member in sorted(members):
            info = zipfile.ZipInfo(member, ZIP_DATE_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3                       # Unix, whatever the building OS
            info.external_attr = (0o755 if member.startswith("binaries/") else 0o644) << 16
            z.writestr(info, members[member], compresslevel=6)
    os.replace(tmp, fmu)


def _forget_modules(package: str) -> None:
    """Drop the staged modules the builder imported, so this process never runs them in place
    of an FMU's own copy (the staging folder is deleted after the build)."""
    for mod in [m for m in sys.modules if m.startswith(package)]:
        del sys.modules[mod]


class _interrupts_between_fmus:
    """Hold Ctrl-C back while one FMU is built, so it lands between two FMUs: an interrupt in the
    middle of a build would leave its temporary folders behind (the bad-input catalogue saw it)."""

    # A Python-level handler, not a signal mask: the kernel may hand SIGINT to any thread that
    # does not block it (numpy's BLAS threads), and Python then raises in the main thread anyway.

    def __enter__(self):
        import threading

        self.installed, self.old, self.caught = False, None, False
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, self._hold)
            self.installed = True
        return self

    def _hold(self, signum, frame):
        self.caught = True

    def __exit__(self, *exc):
        if self.installed:
            # None: a handler not set from Python; Python's own is the one to put back then
            signal.signal(signal.SIGINT, self.old if self.old is not None else signal.default_int_handler)
            if self.caught and exc[0] is None:
                raise KeyboardInterrupt   # the Ctrl-C held back, now that the FMU is complete
        return False


def build_all(out_dir: Path | None = None, names=None, force: bool = False, log=None,
              fmi_version: int = 2) -> list[Path]:
    """Build the FMUs ``names`` (default all of ``REGISTRY``) into ``out_dir`` (default
    :func:`default_out`) as FMI ``fmi_version`` (2 or 3) co-simulation FMUs; return their paths.

    FMUs whose stamp matches the current sources are kept as they are unless ``force``.
    """
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r}: the FMUs are built as FMI 2 or 3")
    out_dir = Path(out_dir) if out_dir is not None else default_out(fmi_version)
    names = list(REGISTRY) if names is None else list(names)
    unknown = [n for n in names if n not in REGISTRY]
    if unknown:
        raise ValueError(f"unknown FMU name(s) {', '.join(unknown)}; known: {', '.join(REGISTRY)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_digest(fmi_version)
    paths, todo = [], []
    for n in names:
        fmu, stamp = out_dir / f"{n}.fmu", out_dir / f"{n}.fmu.stamp"
        if not force and _up_to_date(fmu, stamp, digest):
            if log:
                log(f"{fmu}: up to date")
        else:
            todo.append(n)
        paths.append(fmu)
    if todo:
        with tempfile.TemporaryDirectory(prefix="wmrfmu_stage_") as tmp:
            for n in todo:
                t0 = time.perf_counter()
                with _interrupts_between_fmus():
                    fmu = _build_one(n, out_dir, Path(tmp), digest, fmi_version)
                (out_dir / f"{n}.fmu.stamp").write_text(json.dumps(
                    {"sources": digest, "fmu": _file_digest(fmu)}, indent=1) + "\n")
                if log:
                    log(f"{fmu}: built in {time.perf_counter() - t0:.2f} s")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wmr_cosim.fmus.build", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"FMUs to build (default all: {', '.join(REGISTRY)})")
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default {DEFAULT_OUT}, {DEFAULT_OUT3} with --fmi-version 3)")
    parser.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                        help="FMI 2.0 (pythonfmu, the default) or FMI 3.0 (pythonfmu3) co-simulation")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = parser.parse_args(argv)
    try:
        build_all(args.out, args.names or None, force=args.force, log=print, fmi_version=args.fmi_version)
    except ValueError as e:
        parser.error(str(e))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
