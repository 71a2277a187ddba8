"""Compile and run ``host.c``, a minimal native FMI 2.0 host (dlopen, no Python of its own)."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

HOST_C = Path(__file__).with_name("host.c")


def gcc() -> str | None:
    return shutil.which("gcc")


def compile_host(out_dir: Path) -> Path:
    """``gcc host.c`` into ``out_dir/host``; raises RuntimeError with gcc's output if it fails."""
    exe = Path(out_dir) / "host"
    cc = gcc()
    if cc is None:
        raise RuntimeError("gcc is not installed")
    p = subprocess.run([cc, "-O1", "-Wall", "-Werror", "-pthread", "-o", str(exe), str(HOST_C), "-ldl"],
                       capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"gcc failed on {HOST_C}:\n{p.stdout}{p.stderr}")
    return exe


def unpack(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into ``dest`` (absolute path returned)."""
    dest = Path(dest).resolve()
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def model_info(unpacked: Path) -> tuple[str, str, dict[str, int]]:
    """(model identifier, GUID, {output name: value reference}) of an unpacked FMU (Real outputs)."""
    ident, guid, outputs, _ = _model_info(unpacked)
    return ident, guid, outputs


def input_refs(unpacked: Path) -> dict[str, int]:
    """{input name: value reference} of an unpacked FMU (Real inputs)."""
    return _model_info(unpacked)[3]


def _model_info(unpacked: Path):
    from fmpy import read_model_description

    md = read_model_description(str(unpacked / "modelDescription.xml"))
    refs = {c: {v.name: v.valueReference for v in md.modelVariables if v.causality == c and v.type == "Real"}
            for c in ("output", "input")}
    return md.coSimulation.modelIdentifier, md.guid, refs["output"], refs["input"]


def pystate_offset(library: Path) -> int | None:
    """Offset of pythonfmu's ``(anonymous namespace)::pyState`` in ``library`` (from ``nm -C``),
    or None if the library has no symbol table or no such object (another pythonfmu version)."""
    nm = shutil.which("nm")
    if nm is None:
        return None
    p = subprocess.run([nm, "-C", str(library)], capture_output=True, text=True, timeout=60)
    for line in p.stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[1] in "bBdD" and parts[2] == "(anonymous namespace)::pyState":
            return int(parts[0], 16)
    return None


#: What the probe prints when the shared_ptr is empty after the static destructors.
PROBE_EMPTY = "pyState at exit: empty"
PROBE_SET = "pyState at exit: released once, still set"


def run_host(exe: Path, unpacked: Path, model: str | None = None, *, step: float = 1e-3,
             n_steps: int = 20, outputs: list[str] | None = None, env: dict | None = None,
             probe: bool = False, timeout: float = 120.0, mode: str = "single", threads: int = 2,
             instances: int = 1, rounds: int = 1, inputs: dict[str, float] | None = None,
             timing: bool = False, count: bool = False) -> subprocess.CompletedProcess:
    """Run the host on an unpacked FMU; ``env`` defaults to ``host_env()``.

    ``probe``: also report the state of pythonfmu's ``pyState`` at exit (see host.c; needs
    :func:`pystate_offset`, else ValueError). ``mode``, ``threads``, ``instances``, ``rounds``,
    ``timing`` and ``count`` are host.c's options -m, -j, -n, -r, -t and -c; ``inputs`` ({input
    name: value}) its -i (set before initialisation and before every step). Returns the
    CompletedProcess (text); :func:`parse_values` (mode single) or :func:`parse_instances` read
    the printed outputs, :func:`parse_timing` and :func:`parse_thread_states` the rest."""
    from wmr_cosim.hosts.env import host_env

    ident, guid, vrs, ins = _model_info(unpacked)
    model = model or ident
    names = outputs if outputs is not None else list(vrs)
    args = [str(exe), "-m", mode, "-j", str(threads), "-n", str(instances), "-r", str(rounds)]
    args += [f"-i{ins[k]}={float(v)!r}" for k, v in (inputs or {}).items()]
    args += ["-t"] * timing + ["-c"] * count
    args += [str(unpacked), model, guid, repr(step), str(n_steps)]
    args += [str(vrs[n]) for n in names]
    env = dict(host_env() if env is None else env)
    if probe:
        offset = pystate_offset(unpacked / "binaries" / "linux64" / f"{model}.so")
        if offset is None:
            raise ValueError(f"{unpacked}: no (anonymous namespace)::pyState in {model}.so")
        env["HOST_PROBE_PYSTATE"] = hex(offset)
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)


def parse_values(stdout: str, unpacked: Path) -> dict[str, float]:
    """{output name: value} from the host's "vr value" lines."""
    _, _, vrs = model_info(unpacked)
    by_vr = {vr: name for name, vr in vrs.items()}
    values = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].isdigit():
            values[by_vr[int(parts[0])]] = float(parts[1])
    return values


def parse_instances(stdout: str, unpacked: Path) -> dict[tuple[int, int], dict[str, float]]:
    """{(round, instance): {output name: value}} from the "ROUND INSTANCE VR VALUE" lines of the
    modes other than single."""
    _, _, vrs = model_info(unpacked)
    by_vr = {vr: name for name, vr in vrs.items()}
    values: dict[tuple[int, int], dict[str, float]] = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and all(p.isdigit() for p in parts[:3]):
            values.setdefault((int(parts[0]), int(parts[1])), {})[by_vr[int(parts[2])]] = float(parts[3])
    return values


def parse_timing(stdout: str) -> float | None:
    """Microseconds per set+doStep+get from the "timing:" line (option -t), or None."""
    for line in stdout.splitlines():
        if line.startswith("timing: "):
            return float(line.split(", ", 1)[1].split(" us", 1)[0])
    return None


def parse_thread_states(stdout: str) -> list[int]:
    """The Python thread-state counts printed after each round (option -c), and after the pool's
    threads ended (pool mode), in order."""
    return [int(line.rsplit(":", 1)[1]) for line in stdout.splitlines() if line.startswith("thread states")]
