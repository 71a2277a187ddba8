"""Compile and run ``host3.c``, a minimal native FMI 3.0 host (several FMUs and instances in one
process), and run the same calls through fmpy's ``FMU3Slave`` for its reference values."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from tests.interop.c_host import pystate_offset

HOST3_C = Path(__file__).with_name("host3.c")
#: fmi3PlatformTypes.h and fmi3FunctionTypes.h, copied from the Reference FMUs 0.0.39 (BSD-2)
HEADERS = Path(__file__).with_name("fmi3")
#: what the probe prints for FMU K when its library's shared_ptr is empty after the static destructors
PROBE_EMPTY = "pyState at exit: empty ({})"


def compile_host3(out_dir: Path) -> Path:
    """``gcc host3.c`` into ``out_dir/host3``; raises RuntimeError with gcc's output if it fails."""
    cc = shutil.which("gcc")
    if cc is None:
        raise RuntimeError("gcc is not installed")
    exe = Path(out_dir) / "host3"
    p = subprocess.run([cc, "-O1", "-Wall", "-Werror", f"-I{HEADERS}", "-o", str(exe), str(HOST3_C), "-ldl"],
                       capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"gcc failed on {HOST3_C}:\n{p.stdout}{p.stderr}")
    return exe


class Fmu3:
    """An unpacked FMI 3.0 FMU: its identifier, instantiation token, Float64 outputs and inputs."""

    def __init__(self, unpacked: Path):
        from fmpy import read_model_description

        self.dir = Path(unpacked).resolve()
        md = read_model_description(str(self.dir / "modelDescription.xml"))
        self.model, self.token = md.coSimulation.modelIdentifier, md.guid
        floats = [v for v in md.modelVariables if v.type == "Float64"]
        self.outputs = {v.name: v.valueReference for v in floats if v.causality == "output"}
        self.inputs = {v.name: v.valueReference for v in floats if v.causality == "input"}
        self.library = self.dir / "binaries" / "x86_64-linux" / f"{self.model}.so"


def run_host3(exe: Path, fmus: list[Fmu3], inputs: list[dict[str, float]], *, step: float, n_steps: int,
              instances: int = 1, rounds: int = 1, probe: bool = True, wrapper: tuple[str, ...] = (),
              extra_env: dict[str, str] | None = None, timeout: float = 300.0) -> subprocess.CompletedProcess:
    """host3 on ``fmus`` (every Float64 output read), ``inputs[k]`` ({input name: value}) set on
    FMU k; ``probe``: report each library's pyState at exit (ValueError if a library has none);
    ``wrapper``: a command that runs host3 (valgrind), with ``extra_env`` added to the environment."""
    from wmr_cosim.hosts.env import host_env

    args = [*wrapper, str(exe), "-n", str(instances), "-r", str(rounds)]
    for k, (fmu, values) in enumerate(zip(fmus, inputs)):
        args += [f"-i{k}:{fmu.inputs[name]}={float(x)!r}" for name, x in values.items()]
    args += [repr(step), str(n_steps)]
    for fmu in fmus:
        args += [str(fmu.dir), fmu.model, fmu.token, ",".join(map(str, fmu.outputs.values()))]
    env = dict(host_env(), **(extra_env or {}))
    if probe:
        offsets = [pystate_offset(f.library) for f in fmus]
        if None in offsets:
            raise ValueError(f"no (anonymous namespace)::pyState in {fmus[offsets.index(None)].library}")
        env["HOST_PROBE_PYSTATE"] = ",".join(hex(o) for o in offsets)
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)


def parse_host3(stdout: str, fmus: list[Fmu3]) -> dict[tuple[int, int, int], dict[str, float]]:
    """{(round, FMU index, instance): {output name: value}} from the "ROUND FMU INSTANCE VR VALUE" lines."""
    names = [{vr: n for n, vr in f.outputs.items()} for f in fmus]
    values: dict[tuple[int, int, int], dict[str, float]] = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 5 and all(p.isdigit() for p in parts[:4]):
            r, k, j, vr = map(int, parts[:4])
            values.setdefault((r, k, j), {})[names[k][vr]] = float(parts[4])
    return values


def fmpy_values(fmu: Fmu3, inputs: dict[str, float], *, step: float,
                n_steps: int) -> dict[str, float]:
    """The Float64 outputs after ``n_steps`` through fmpy's FMU3Slave, with host3's calls
    (inputs set before initialisation and before every step, start time 0, time k * step)."""
    from fmpy.fmi3 import FMU3Slave

    s = FMU3Slave(guid=fmu.token, unzipDirectory=str(fmu.dir), modelIdentifier=fmu.model,
                  instanceName="fmpy")
    s.instantiate()
    try:
        refs, ins = list(fmu.outputs.values()), [fmu.inputs[n] for n in inputs]
        vals = [float(x) for x in inputs.values()]
        if ins:
            s.setFloat64(ins, vals)
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        for k in range(n_steps):
            if ins:
                s.setFloat64(ins, vals)
            s.doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
        out = dict(zip(fmu.outputs, s.getFloat64(refs)))
        s.terminate()
    finally:
        s.freeInstance()
    return out
