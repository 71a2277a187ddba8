"""A recorded column holds the variable it names, for any ``record`` list (any subset, any order,
Real and Integer mixed) and for FMUs whose model description is not sorted by value reference
(as third-party FMUs may be): the recorder's fast paths (one copy, one take, scattered columns)
must each put every value under its own name.

The oracle is independent of the recorder: the Trajectory block's outputs are a function of time
(components.trajectories, the same numbers bit for bit), the gain's step counter n is the row
number, and its y = k u follows the trajectory's x_r it is fed (one step late: sampled).
"""
from __future__ import annotations

import random
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, TrajectoryParams
from wmr_cosim.master.system import load_system

STEP, STOP = 0.01, 0.05
K = 3.0   # the gain's k


def _shuffle_declarations(src: Path, dst: Path, seed: int) -> None:
    """A copy of an FMU whose ScalarVariables are declared in a shuffled order (value
    references unchanged), with the ModelStructure's 1-based indices following them."""
    with zipfile.ZipFile(src) as z:
        files = {i.filename: z.read(i.filename) for i in z.infolist()}
    root = ET.fromstring(files["modelDescription.xml"])
    mv = root.find("ModelVariables")
    old = list(mv)
    new = old[:]
    random.Random(seed).shuffle(new)
    index = {id(sv): i + 1 for i, sv in enumerate(new)}
    new_of_old = {str(i + 1): str(index[id(sv)]) for i, sv in enumerate(old)}
    for sv in old:
        mv.remove(sv)
    mv.extend(new)
    for unknown in root.iter("Unknown"):
        unknown.set("index", new_of_old[unknown.get("index")])
        deps = unknown.get("dependencies")
        if deps:
            unknown.set("dependencies", " ".join(new_of_old[d] for d in deps.split()))
    for section in root.find("ModelStructure"):   # FMI 2.0: each list in index order
        unknowns = sorted(section, key=lambda u: int(u.get("index")))
        for u in unknowns:
            section.remove(u)
        section.extend(unknowns)
    files["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    with zipfile.ZipFile(dst, "w") as z:
        for name, data in files.items():
            z.writestr(name, data)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, fmu_dir) -> Path:
    from wmr_cosim.fmus.build import build_all

    out = tmp_path_factory.mktemp("record_fmus")
    (traj,) = build_all(out, ["Trajectory"])
    _shuffle_declarations(traj, out / "Shuffled.fmu", seed=3)
    (out / "MsTestGain.fmu").write_bytes((fmu_dir / "MsTestGain.fmu").read_bytes())
    return out


def test_the_shuffled_copy_is_declared_out_of_value_reference_order(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus / "Shuffled.fmu"))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    assert [v.valueReference for v in outs] != sorted(v.valueReference for v in outs)
    assert {v.name for v in outs} == set(REFERENCE_OUTPUTS)
    assert [u.variable.name for u in md.outputs] == [v.name for v in outs]


def _system(fmus: Path, folder: Path, records: dict[str, list[str] | None]) -> Path:
    def rec(name):
        return "" if records[name] is None else f"record = {records[name]!r}".replace("'", '"')

    text = textwrap.dedent(f"""
        connections = ["trajectory.x_r -> gain.u"]
        [system]
        name = "record"
        stop = {STOP}
        step = {STEP}
        [instances.trajectory]
        fmu = "{(fmus / 'Trajectory.fmu').as_posix()}"
        {rec('trajectory')}
        [instances.shuffled]
        fmu = "{(fmus / 'Shuffled.fmu').as_posix()}"
        {rec('shuffled')}
        [instances.gain]
        fmu = "{(fmus / 'MsTestGain.fmu').as_posix()}"
        parameters = {{ k = {K} }}
        {rec('gain')}
    """)
    path = folder / "record.toml"
    path.write_text(text)
    return path


def _check_columns(res, records, names: dict[str, list[str]]) -> None:
    t = res["time"]
    np.testing.assert_allclose(t, STEP * np.arange(len(t)), rtol=0, atol=1e-12)
    traj = TrajectoryParams().build()
    expected = {f"{inst}.{v}": np.array([getattr(traj(tk), v) for tk in t])
                for inst in ("trajectory", "shuffled") for v in REFERENCE_OUTPUTS}
    expected["gain.n"] = np.arange(len(t))
    # sampled-data timing (the default): the gain's step from t_k takes x_r(t_k), so its y
    # (direct feedthrough of the held input) at t_{k+1} is K x_r(t_k); at t0, K x_r(t0)
    x_r = expected["trajectory.x_r"]
    expected["gain.y"] = K * np.concatenate([x_r[:1], x_r[:-1]])
    columns = [c for c in res.dtype.names if c != "time"]
    want = [f"{inst}.{v}" for inst in ("trajectory", "shuffled", "gain")
            for v in (records[inst] if records[inst] is not None else names[inst])]
    assert columns == want, "the columns are the record lists, in their order"
    for c in columns:
        np.testing.assert_array_equal(res[c], expected[c], err_msg=c)


def _subset(values):
    return st.none() | st.permutations(values).flatmap(
        lambda p: st.integers(0, len(p)).map(lambda n: list(p[:n])))


@settings(max_examples=12, deadline=None)
@given(records=st.fixed_dictionaries({"trajectory": _subset(REFERENCE_OUTPUTS),
                                      "shuffled": _subset(REFERENCE_OUTPUTS),
                                      "gain": _subset(["y", "n"])}))
def test_every_recorded_column_is_the_variable_it_names(fmus, tmp_path_factory, records):
    from fmpy import read_model_description

    folder = tmp_path_factory.mktemp("rec")
    names = {inst: [v.name for v in read_model_description(str(fmus / f)).modelVariables
                    if v.causality == "output"]
             for inst, f in (("trajectory", "Trajectory.fmu"), ("shuffled", "Shuffled.fmu"),
                             ("gain", "MsTestGain.fmu"))}
    res = load_system(_system(fmus, folder, records)).run(out=False, progress=False)
    _check_columns(res, records, names)


@pytest.mark.parametrize("records", [
    # every output recorded, in value-reference order: the one-copy path ...
    {"trajectory": None, "shuffled": None, "gain": None},
    # ... one instance out of order: the take path; Integer first: the scattered path
    {"trajectory": ["y_r", "x_r"] + list(REFERENCE_OUTPUTS[2:]), "shuffled": None, "gain": ["n", "y"]},
    {"trajectory": list(REFERENCE_OUTPUTS), "shuffled": [], "gain": ["y"]},
    {"trajectory": [], "shuffled": list(reversed(REFERENCE_OUTPUTS)), "gain": []},
], ids=["defaults", "swapped", "sorted", "reversed"])
def test_the_recorder_paths_each_name_their_columns(fmus, tmp_path, records):
    from fmpy import read_model_description

    names = {inst: [v.name for v in read_model_description(str(fmus / f)).modelVariables
                    if v.causality == "output"]
             for inst, f in (("trajectory", "Trajectory.fmu"), ("shuffled", "Shuffled.fmu"),
                             ("gain", "MsTestGain.fmu"))}
    res = load_system(_system(fmus, tmp_path, records)).run(out=tmp_path / "r.csv", progress=False)
    _check_columns(res, records, names)
    from wmr_cosim.master.results import read_results

    back = read_results(tmp_path / "r.csv")
    for c in res.dtype.names:
        np.testing.assert_allclose(back[c], res[c], rtol=1e-15, atol=0, err_msg=c)
