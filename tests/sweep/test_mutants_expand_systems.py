"""A study's expansion over real system files (issue 30, mutation testing of
:mod:`wmr_cosim.sweep.expand` and ``run_ids``): every run of systems x grid x draws with its
dict, the checks of every run before the first starts (each refusal's exact text), the FMU
swap (:func:`~wmr_cosim.sweep.expand.with_fmus`) and the checks done once per study.

No FMU is built: the system files here use stand-in FMUs, zip files with a model description
and an empty binary, which is all that loading a system reads (nothing here runs them), so
every test takes milliseconds where the sweep's other tests build the paper's FMUs first.
"""
from __future__ import annotations

import hashlib
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.master.system import System, load_system
from wmr_cosim.sweep import expand as ex
from wmr_cosim.sweep import study as study_mod
from wmr_cosim.sweep.model import Parameter
from wmr_cosim.sweep.run_ids import run_id, system_digest

#: model -> its variables (name, causality, variability, start, min, max); all Real
MODELS = {
    "Plant": [("x", "output", "continuous", 0.0, None, None), ("y", "output", "continuous", 0.0, None, None),
              ("phi", "output", "continuous", 0.0, None, None),
              ("r", "parameter", "fixed", 0.15, 0.01, 1.0), ("noise", "parameter", "fixed", 0.0, 0.0, None),
              ("tau", "input", "continuous", 0.0, None, None)],
    "Reference": [("x_r", "output", "continuous", 0.0, None, None), ("y_r", "output", "continuous", 0.0, None, None),
                  ("phi_r", "output", "continuous", 0.0, None, None),
                  ("radius", "parameter", "fixed", 1.0, None, None)],
    "Ctl": [("tau_r", "output", "continuous", 0.0, None, None), ("tau_l", "output", "continuous", 0.0, None, None),
            ("time_saturated", "output", "continuous", 0.0, None, None),
            ("x", "input", "continuous", 0.0, None, None), ("gain", "parameter", "fixed", 1.0, None, None)],
    # the same interface without time_saturated
    "CtlLean": [("tau_r", "output", "continuous", 0.0, None, None), ("tau_l", "output", "continuous", 0.0, None, None),
                ("x", "input", "continuous", 0.0, None, None), ("gain", "parameter", "fixed", 1.0, None, None)],
    # no input x for the connection plant.x -> controller.x
    "CtlDeaf": [("tau_r", "output", "continuous", 0.0, None, None), ("tau_l", "output", "continuous", 0.0, None, None),
                ("gain", "parameter", "fixed", 1.0, None, None)],
}


def _description(model: str) -> str:
    rows, outputs = [], []
    for i, (name, caus, var, start, lo, hi) in enumerate(MODELS[model]):
        initial = ' initial="exact"' if caus == "output" else ""
        bounds = (f' min="{lo}"' if lo is not None else "") + (f' max="{hi}"' if hi is not None else "")
        rows.append(f'<ScalarVariable name="{name}" valueReference="{i}" causality="{caus}" '
                    f'variability="{var}"{initial}><Real start="{start}"{bounds}/></ScalarVariable>')
        if caus == "output":
            outputs.append(f'<Unknown index="{i + 1}" dependencies=""/>')
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
            f'modelName="{model}" guid="{{{model}-0001}}" generationTool="wmr-cosim tests">'
            f'<CoSimulation modelIdentifier="{model}" canHandleVariableCommunicationStepSize="true"/>'
            f'<ModelVariables>{"".join(rows)}</ModelVariables>'
            f'<ModelStructure><Outputs>{"".join(outputs)}</Outputs></ModelStructure></fmiModelDescription>')


def _stand_in(folder: Path, model: str) -> Path:
    from fmpy import platform, sharedLibraryExtension

    path = folder / f"{model}.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", _description(model))
        z.writestr(f"binaries/{platform}/{model}{sharedLibraryExtension}", b"")
    return path


SYSTEM = """
    connections = ["plant.x -> controller.x", "controller.tau_r -> plant.tau"]
    [system]
    stop = 2.0
    step = 0.1
    output = "out.csv"
    [instances.plant]
    fmu = "fmus/Plant.fmu"
    {plant}
    [instances.trajectory]
    fmu = "fmus/Reference.fmu"
    [instances.controller]
    fmu = "fmus/Ctl.fmu"
    decimation = 2
    parameters = {{ gain = 4.0 }}
    {controller}
"""


@pytest.fixture
def folder(tmp_path) -> Path:
    """tmp_path with fmus/ (the stand-ins) and system files a.toml and b.toml (b: r = 0.2)."""
    (tmp_path / "fmus").mkdir()
    for m in MODELS:
        _stand_in(tmp_path / "fmus", m)
    write_system(tmp_path, "a.toml")
    write_system(tmp_path, "b.toml", plant="parameters = { r = 0.2 }")
    return tmp_path


def write_system(folder: Path, name: str, plant: str = "", controller: str = "") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(SYSTEM.format(plant=plant, controller=controller)))
    return path


def load(folder: Path, text: str, name: str = "s.toml"):
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return study_mod.load_study(path)


def refusal(folder: Path, text: str) -> str:
    with pytest.raises(UserError) as e:
        load(folder, text)
    msg = str(e.value)
    assert msg.startswith(f"{folder / 's.toml'}: ") and "\n" not in msg
    return msg[len(f"{folder / 's.toml'}: "):]


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


METRICS = '[study]\nmetrics_from = 0.5\nmetrics = ["table1", "rms_torque"]\n'


# -- the runs ------------------------------------------------------------------------------------

def test_a_grid_study_is_every_system_times_every_combination(folder):
    s = load(folder, METRICS + """
        [systems]
        A = "a.toml"
        B = "b.toml"
        [parameters.k]
        set = ["controller.gain"]
        values = [1.0, 2.0]
        [parameters.ctl]
        set = "controller.fmu"
        values = ["fmus/Ctl.fmu", "fmus/CtlLean.fmu"]
        [parameters.r]
        set = ["plant.r", "plant.noise"]
        linspace = [0.1, 0.3, 3]
    """)
    runs = s.runs
    assert len(runs) == 2 * 2 * 2 * 3 == len({r["run_id"] for r in runs})
    # system by system, then the grid's product in parameter order (the last one fastest)
    assert [(r["system"], r["params"]["k"], r["params"]["ctl"], r["params"]["r"]) for r in runs[:7]] == [
        ("A", 1.0, "Ctl.fmu", 0.1), ("A", 1.0, "Ctl.fmu", 0.2), ("A", 1.0, "Ctl.fmu", pytest.approx(0.3)),
        ("A", 1.0, "CtlLean.fmu", 0.1), ("A", 1.0, "CtlLean.fmu", 0.2),
        ("A", 1.0, "CtlLean.fmu", pytest.approx(0.3)), ("A", 2.0, "Ctl.fmu", 0.1)]
    assert [r["system"] for r in runs] == ["A"] * 12 + ["B"] * 12
    run = runs[4]
    fmus = {m: sha(folder / "fmus" / f"{m}.fmu") for m in MODELS}
    assert run["system_file"] == "a.toml" and run["sample"] == -1
    assert run["values"] == {"controller.gain": 1.0, "plant.r": 0.2, "plant.noise": 0.2}
    assert run["fmus"] == {"controller": fmus["CtlLean"]}
    assert run["instance_fmus"] == {"plant": fmus["Plant"], "trajectory": fmus["Reference"],
                                    "controller": fmus["Ctl"]}
    assert run["system_sha"] == sha(folder / "a.toml")
    assert run["system_digest"] == system_digest((folder / "a.toml").read_bytes())
    assert run["files"] == {sha(folder / "a.toml"): "a.toml", fmus["Plant"]: "Plant.fmu",
                            fmus["Reference"]: "Reference.fmu", fmus["Ctl"]: "Ctl.fmu",
                            fmus["CtlLean"]: "CtlLean.fmu"}
    assert (run["stop"], run["step"], run["metrics_from"]) == (None, None, 0.5)
    assert run["run_id"] == run_id(run)
    # every file read once, named by its content: two systems, four FMUs (the two the grid uses
    # and the two the systems name besides)
    assert set(s.files) == {sha(folder / "a.toml"), sha(folder / "b.toml"), fmus["Plant"], fmus["Reference"],
                            fmus["Ctl"], fmus["CtlLean"]}
    assert s.files[fmus["CtlLean"]] == ("CtlLean.fmu", (folder / "fmus" / "CtlLean.fmu").read_bytes())
    assert s.file_paths[fmus["CtlLean"]] == (folder / "fmus" / "CtlLean.fmu").resolve()
    assert s.file_paths[sha(folder / "b.toml")] == (folder / "b.toml").resolve()


def test_a_random_study_draws_once_for_every_system_and_grid_point(folder):
    s = load(folder, METRICS + """
        samples = 3
        seed = 5
        [systems]
        A = "a.toml"
        B = "b.toml"
        [parameters.k]
        set = "controller.gain"
        values = [1.0, 2.0]
        [parameters.noise]
        set = "plant.noise"
        distribution = "uniform"
        low = 0.0
        high = 0.5
        [parameters.r]
        set = "plant.r"
        distribution = "normal"
        mean = 0.5
        std = 0.01
    """)
    rng = np.random.default_rng(5)
    noise = ex.draw(rng, Parameter("noise", ["plant.noise"], distribution="uniform",
                                   args={"low": 0.0, "high": 0.5}), 3)
    r = ex.draw(rng, Parameter("r", ["plant.r"], distribution="normal", args={"mean": 0.5, "std": 0.01}), 3)
    assert len(s.runs) == 2 * 2 * 3
    for i, run in enumerate(s.runs):
        j = i % 3
        assert (run["system"], run["params"]["k"], run["sample"]) == ("AB"[i // 6], [1.0, 2.0][(i // 3) % 2], j)
        assert run["params"]["noise"] == noise[j] and run["params"]["r"] == r[j]
        assert run["values"] == {"controller.gain": run["params"]["k"], "plant.noise": noise[j], "plant.r": r[j]}


def test_a_run_twice_in_the_grid_runs_once(folder):
    s = load(folder, METRICS + '[systems]\nA = "a.toml"\n[parameters.k]\nset = "controller.gain"\n'
                               'values = [1.0, 3.0, 1.0]\n')
    assert [r["params"]["k"] for r in s.runs] == [1.0, 3.0]


def test_the_studys_times_are_in_every_run(folder):
    s = load(folder, '[study]\nstop = 1.0\nstep = 0.05\nmetrics_from = 0.5\nmetrics = ["table1"]\n'
                     '[systems]\nA = "a.toml"\n')
    (run,) = s.runs
    assert (run["stop"], run["step"], run["metrics_from"], run["metrics"]) == (1.0, 0.05, 0.5, ["table1"])
    assert run["roles"] == {"plant": "plant", "trajectory": "trajectory", "controller": "controller"}


# -- the checks before the first run -------------------------------------------------------------

def test_a_system_that_does_not_load_is_named_by_its_label(folder):
    (folder / "c.toml").write_text('[system]\nstop = 1.0\nstep = 0.1\n[instances.p]\nfmu = "none.fmu"\n')
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\nC = "c.toml"\n')
    assert msg.startswith(f"[systems] C: {folder / 'c.toml'}: instance 'p': FMU file none.fmu not found")


def test_a_bad_stop_or_step_is_named_with_the_system(folder):
    msg = refusal(folder, '[study]\nstop = 1.0\nstep = 2.0\nmetrics_from = 0.0\n[systems]\nA = "a.toml"\n')
    assert msg.startswith(f"[study] stop/step for system A: {folder / 'a.toml'}: ")


@pytest.mark.parametrize("metrics_from, ok", [(0.0, True), (1.95, True), (2.0, False), (-0.1, False)])
def test_the_metric_window_starts_within_the_systems_time_span(folder, metrics_from, ok):
    text = f'[study]\nmetrics_from = {metrics_from}\nmetrics = ["table1"]\n[systems]\nA = "a.toml"\n'
    if ok:
        assert load(folder, text).runs[0]["metrics_from"] == metrics_from
    else:
        assert refusal(folder, text) == (f"[study] metrics_from = {metrics_from} s must lie in [start, stop) = "
                                         f"[0.0, 2.0) s of system A")


def test_the_metric_window_follows_the_studys_stop(folder):
    text = '[study]\nstop = 1.0\nmetrics_from = 1.5\nmetrics = ["table1"]\n[systems]\nA = "a.toml"\n'
    assert refusal(folder, text) == "[study] metrics_from = 1.5 s must lie in [start, stop) = [0.0, 1.0) s of system A"


def test_a_role_without_its_instance_is_named(folder):
    msg = refusal(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["rms_torque"]\n'
                          'instances = { controller = "ctl" }\n[systems]\nA = "a.toml"\n')
    assert msg == (f"[study] instances: system A ({folder / 'a.toml'}) has no instance 'ctl' for the metrics; "
                   f"name it in [study] instances")


def test_a_metric_whose_output_the_fmu_lacks_says_what_to_do(folder):
    msg = refusal(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["time_saturated"]\n[systems]\nA = "a.toml"\n'
                          '[parameters.ctl]\nset = "controller.fmu"\nvalues = ["fmus/CtlLean.fmu"]\n')
    assert msg == ("system A: metric 'time_saturated' reads controller.time_saturated but CtlLean.fmu "
                   "(instance 'controller') has no output 'time_saturated'; drop 'time_saturated' from "
                   "[study] metrics or use an FMU with that output")


def test_a_pose_the_fmu_lacks_is_needed_by_every_metric(folder):
    msg = refusal(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["rms_torque"]\n'
                          'instances = { plant = "controller" }\n[systems]\nA = "a.toml"\n')
    assert msg == ("system A: every metric reads controller.x but Ctl.fmu (instance 'controller') has no "
                   "output 'x'; use an FMU with that output")


def test_an_output_not_recorded_names_the_record_to_extend(folder):
    write_system(folder, "a.toml", controller='record = ["tau_r"]')
    msg = refusal(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["rms_torque"]\n[systems]\nA = "a.toml"\n')
    assert msg == (f"system A: metric 'rms_torque' reads controller.tau_l but {folder / 'a.toml'} does not "
                   f"record it; add 'tau_l' to [instances.controller] record")
    write_system(folder, "a.toml", controller='record = ["tau_r", "tau_l"]')
    assert len(load(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["rms_torque"]\n'
                            '[systems]\nA = "a.toml"\n').runs) == 1


def test_a_swapped_fmu_records_every_output(folder):
    # the system records only tau_r; the FMU swapped in records all its outputs
    write_system(folder, "a.toml", controller='record = ["tau_r"]')
    s = load(folder, '[study]\nmetrics_from = 0.0\nmetrics = ["rms_torque"]\n[systems]\nA = "a.toml"\n'
                     '[parameters.ctl]\nset = "controller.fmu"\nvalues = ["fmus/CtlLean.fmu"]\n')
    assert len(s.runs) == 1


def test_a_value_the_system_refuses_names_the_entry_and_system(folder):
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\n[parameters.r]\nset = "plant.r"\n'
                                    'values = [0.5, 5.0]\n')
    assert msg.startswith(f"[parameters.r] sets plant.r = 5.0 on system A: {folder / 'a.toml'}: ")
    assert "plant" in msg and "'r'" in msg


def test_a_misspelt_target_gets_the_near_names(folder):
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\n[parameters.r]\nset = "plant.noize"\nvalues = [0.5]\n')
    assert msg == (f"[parameters.r] sets plant.noize = 0.5 on system A: {folder / 'a.toml'}: instance 'plant', "
                   f"variable 'noize' is given a value but Plant.fmu has no such variable; did you mean 'noise'? "
                   f"(`wmr-cosim info Plant.fmu` lists its variables)")


def test_a_swap_into_an_unknown_instance_is_named(folder):
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\n[parameters.c]\nset = "ctrl.fmu"\n'
                                    'values = ["fmus/Ctl.fmu"]\n')
    assert msg == (f"[parameters.c]: {folder / 'a.toml'}: unknown instance 'ctrl'; the instances are plant, "
                   f"trajectory, controller")


def test_a_swap_into_an_fmu_without_a_connected_input_is_named(folder):
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\n[parameters.c]\nset = "controller.fmu"\n'
                                    'values = ["fmus/Ctl.fmu", "fmus/CtlDeaf.fmu"]\n')
    assert msg == (f"[parameters.c]: {folder / 'a.toml'}: instance 'controller': CtlDeaf.fmu has no input 'x' "
                   f"for connection plant.x -> controller.x; swap in an FMU with the same interface")


def test_with_fmus_keeps_the_instance_but_its_fmu(folder):
    base = load_system(folder / "a.toml")
    assert ex.with_fmus(base, {}) is base
    new = ex.with_fmus(base, {"controller": folder / "fmus" / ".." / "fmus" / "CtlLean.fmu"})
    old, inst = base.instances["controller"], new.instances["controller"]
    assert inst.fmu == (folder / "fmus" / "CtlLean.fmu").resolve() and old.fmu.name == "Ctl.fmu"
    assert (inst.decimation, inst.parameters) == (2, {"gain": 4.0})
    assert inst.record == ["tau_r", "tau_l"]
    assert new.instances["plant"] is base.instances["plant"] and list(new.instances) == list(base.instances)
    assert new.stats is None and new.path == base.path


def test_each_system_and_value_is_checked_once_per_study(folder, monkeypatch):
    swaps, values = [], []
    real_with_fmus, real_with_values = ex.with_fmus, System.with_values

    def with_fmus(system, fmus):
        swaps.append(dict(fmus))
        return real_with_fmus(system, fmus)

    def with_values(self, vals):
        values.append(dict(vals))
        return real_with_values(self, vals)

    monkeypatch.setattr(ex, "with_fmus", with_fmus)
    monkeypatch.setattr(System, "with_values", with_values)
    s = load(folder, METRICS + """
        samples = 2
        [systems]
        A = "a.toml"
        [parameters.ctl]
        set = "controller.fmu"
        values = ["fmus/Ctl.fmu", "fmus/CtlLean.fmu"]
        [parameters.k]
        set = "controller.gain"
        values = [1.0, 2.0]
        [parameters.noise]
        set = "plant.noise"
        distribution = "choice"
        values = [0.25]
    """)
    assert len(s.runs) == 2 * 2 * 2   # the sample is part of a run: two runs of equal draws
    ctl, lean = (str((folder / "fmus" / m).resolve()) for m in ("Ctl.fmu", "CtlLean.fmu"))
    assert swaps == [{"controller": ctl}, {"controller": lean}]
    # per swapped system: each gain once, the noise once
    assert values == [{"controller.gain": 1.0}, {"plant.noise": 0.25}, {"controller.gain": 2.0},
                      {"controller.gain": 1.0}, {"plant.noise": 0.25}, {"controller.gain": 2.0}]


def test_entry_of_names_the_first_parameter_with_the_target(folder):
    study = load(folder, METRICS + '[systems]\nA = "a.toml"\n')
    study.parameters = [Parameter("a", ["p.x"], values=[1]), Parameter("b", ["p.x", "p.y"], values=[1])]
    assert ex.entry_of(study, "p.x") == "[parameters.a]" and ex.entry_of(study, "p.y") == "[parameters.b]"


def test_each_system_is_checked_on_its_own(folder):
    # b records only tau_r: the same FMUs as a, but its own record, so its own refusal
    write_system(folder, "b.toml", controller='record = ["tau_r"]')
    msg = refusal(folder, METRICS + '[systems]\nA = "a.toml"\nB = "b.toml"\n')
    assert msg == (f"system B: metric 'rms_torque' reads controller.tau_l but {folder / 'b.toml'} does not "
                   f"record it; add 'tau_l' to [instances.controller] record")


def test_the_fmu_folders_given_are_looked_in_first(folder):
    text = (folder / "a.toml").read_text().replace('"fmus/', '"elsewhere/')
    (folder / "moved.toml").write_text(text)
    path = folder / "s.toml"
    path.write_text(METRICS + '[systems]\nM = "moved.toml"\n')
    s = study_mod.load_study(path, fmu_dirs=[folder / "fmus"])
    (run,) = s.runs
    assert run["instance_fmus"]["plant"] == sha(folder / "fmus" / "Plant.fmu")
    assert s.file_paths[run["instance_fmus"]["plant"]] == (folder / "fmus" / "Plant.fmu").resolve()


def test_a_systems_warnings_are_silenced_while_the_study_loads_it(folder):
    # controller.x fed by nobody: loading the system alone warns; the study says nothing
    text = (folder / "a.toml").read_text().replace('"plant.x -> controller.x", ', "")
    (folder / "unfed.toml").write_text(text)
    with pytest.warns(Warning, match="input not connected"):
        load_system(folder / "unfed.toml")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = load(folder, METRICS + '[systems]\nU = "unfed.toml"\n[parameters.k]\nset = "controller.gain"\n'
                                   'values = [1.0, 2.0]\n')
    assert len(s.runs) == 2
