"""SSP 1.0 export/import: round trip, validation, and the archive running in libcosimpy and ecospy."""
from __future__ import annotations

import filecmp
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from wmr_cosim.hosts.drivers import run_ssp
from wmr_cosim.master.ssp import NS, SspError, export_ssp, import_ssp
from tests.interop.fmpy_reference import run_jacobi

TOL = 1e-9


@pytest.fixture
def loop_system(interop_fmus):
    """A feedback loop of two FMUs: counter.x -> gain.u, gain.y -> counter.u."""
    return {
        "instances": {
            "counter": {"fmu": str(interop_fmus["counter"]), "parameters": {"k": 2.0, "x0": 0.7}},
            "gain": {"fmu": str(interop_fmus["gain"]), "parameters": {"gain": -1.5, "offset": 0.25}},
        },
        "connections": [("counter.x", "gain.u"), ("gain.y", "counter.u")],
        "start": 0.0, "stop": 0.5, "step": 1e-3,
    }


def _strip_fmu(system: dict) -> dict:
    return {**system, "instances": {k: {kk: vv for kk, vv in v.items() if kk != "fmu"}
                                    for k, v in system["instances"].items()}}


def test_round_trip(loop_system, tmp_path):
    ssp = export_ssp(loop_system, tmp_path / "loop.ssp")
    back = import_ssp(ssp, tmp_path / "imported")
    assert _strip_fmu(back) == _strip_fmu(loop_system)
    for name, spec in loop_system["instances"].items():
        assert filecmp.cmp(spec["fmu"], back["instances"][name]["fmu"], shallow=False)
    # and again: export(import(export(x))) gives the same system
    again = import_ssp(export_ssp(back, tmp_path / "again.ssp"), tmp_path / "again")
    assert _strip_fmu(again) == _strip_fmu(loop_system)


def test_round_trip_types_decimation_and_shared_fmu(interop_fmus, tmp_path):
    system = {
        "instances": {
            "a": {"fmu": str(interop_fmus["counter"]), "parameters": {"k": 1, "u": -2.5e-17}},
            "b": {"fmu": str(interop_fmus["counter"]), "parameters": {}, "decimation": 4},
        },
        "connections": [("a.x", "b.u")],
        "start": 1.5, "stop": 2.0, "step": 0.01,
    }
    ssp = export_ssp(system, tmp_path / "s.ssp")
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
    assert names.count("resources/InteropCounter.fmu") == 1  # one copy for two instances
    back = import_ssp(ssp, tmp_path / "out")
    assert _strip_fmu(back) == _strip_fmu(system)
    assert isinstance(back["instances"]["a"]["parameters"]["k"], float)


def test_ssd_content(loop_system, tmp_path):
    ssp = export_ssp(loop_system, tmp_path / "loop.ssp", name="loop")
    with zipfile.ZipFile(ssp) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/InteropCounter.fmu",
                                        "resources/InteropGain.fmu"]
        xml = z.read("SystemStructure.ssd").decode()
    # literal prefixes: libcosim (boost ptree) and ecos (pugixml) match them textually
    assert "<ssd:SystemStructureDescription" in xml and "<ssc:Real" in xml and "<ssv:Real" in xml
    root = ET.fromstring(xml)
    assert root.tag == f"{{{NS['ssd']}}}SystemStructureDescription"
    assert root.get("version") == "1.0" and root.get("name") == "loop"
    kinds = {c.get("name"): c.get("kind") for c in root.iter(f"{{{NS['ssd']}}}Connector")}
    assert kinds["x"] == "output" and kinds["u"] == "input" and kinds["k"] == "parameter"
    fs = root.find(".//{%s}FixedStepAlgorithm" % NS["osp"])
    assert float(fs.get("baseStepSize")) == 1e-3


@pytest.mark.parametrize("mutate, message", [
    (lambda s: s["connections"].append(("counter.x", "nobody.u")), "unknown instance 'nobody'"),
    (lambda s: s["connections"].append(("counter.nope", "gain.u")), "has no variable 'nope'"),
    (lambda s: s["connections"].append(("counter.u", "gain.u")), "must start at an output"),
    (lambda s: s["connections"].append(("counter.x", "gain.y")), "must end at an input"),
    (lambda s: s["connections"].append(("counter.t", "gain.u")), "already fed by counter.x"),
    (lambda s: s["connections"].append(("counter.n", "counter.u")), "type mismatch Integer -> Real"),
    (lambda s: s["instances"]["gain"]["parameters"].update(gain="big"), "needs a number"),
    (lambda s: s["instances"]["gain"]["parameters"].update(y=1.0), "only parameters and inputs"),
    (lambda s: s["instances"]["gain"].update(fmu="/nonexistent/X.fmu"), "FMU file not found"),
    (lambda s: s.update(step=0.0), "step must be a positive number"),
])
def test_export_validation(loop_system, tmp_path, mutate, message):
    mutate(loop_system)
    with pytest.raises(SspError, match=message):
        export_ssp(loop_system, tmp_path / "bad.ssp")
    assert not (tmp_path / "bad.ssp").exists()


def test_import_errors(tmp_path, loop_system):
    with pytest.raises(SspError, match="not found"):
        import_ssp(tmp_path / "none.ssp", tmp_path / "o")
    (tmp_path / "junk.ssp").write_text("not a zip")
    with pytest.raises(SspError, match="not a zip"):
        import_ssp(tmp_path / "junk.ssp", tmp_path / "o")
    ssp = export_ssp(loop_system, tmp_path / "ok.ssp")
    with zipfile.ZipFile(ssp) as z:
        xml = z.read("SystemStructure.ssd").decode()
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("SystemStructure.ssd", xml.replace('endConnector="u"', 'endConnector="zz"', 1))
        z.writestr("resources/InteropCounter.fmu", b"")
        z.writestr("resources/InteropGain.fmu", b"")
    with pytest.raises(SspError, match="declares no connector 'zz'"):
        import_ssp(broken, tmp_path / "o2")


def test_import_from_folder(loop_system, tmp_path):
    ssp = export_ssp(loop_system, tmp_path / "loop.ssp")
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(folder)
    back = import_ssp(folder, tmp_path / "out")
    assert _strip_fmu(back) == _strip_fmu(loop_system)


def test_exported_ssp_runs_in_host_like_fmpy(host, loop_system, tmp_path):
    ssp = export_ssp(loop_system, tmp_path / "loop.ssp")
    res = run_ssp(host, ssp)
    n = round(loop_system["stop"] / loop_system["step"])
    ref = run_jacobi(loop_system["instances"], loop_system["connections"],
                     start=0.0, step=loop_system["step"], n=n)
    assert sorted(res) == sorted(ref)
    np.testing.assert_allclose(res["time"], ref["time"], rtol=0, atol=TOL)
    worst = 0.0
    for key in ref:
        if key == "time":
            continue
        worst = max(worst, float(np.max(np.abs(np.asarray(res[key], float) - ref[key]))))
        np.testing.assert_allclose(res[key], ref[key], rtol=0, atol=TOL, err_msg=key)
    print(f"{host} SSP loop: max |host - fmpy| = {worst:.3e}")
    # the parameters were applied and the loop is closed (gain.y feeds counter.u)
    assert res["counter.x"][0] == pytest.approx(0.7)
    assert res["gain.y"][2] == pytest.approx(-1.5 * res["counter.x"][1] + 0.25)


def test_host_file_writers_record_the_outputs(host, loop_system, tmp_path):
    # bench_hosts.py's equal work (issue 29): the host writes every recorded output every step
    # with its own writer (libcosim's file observer, ecos' CSV writer); its text has 6 digits
    ssp = export_ssp(loop_system, tmp_path / "loop.ssp")
    res = run_ssp(host, ssp, output_dir=tmp_path / "files")
    ref = run_ssp(host, ssp)
    assert list(res) == ["time"]
    np.testing.assert_allclose(res["time"], ref["time"], rtol=0, atol=1e-12)
    files = sorted((tmp_path / "files").glob("*.csv"))
    assert files, f"{host} wrote no CSV into {tmp_path / 'files'}"
    rows = {f: [r.split(",") for r in f.read_text().splitlines()] for f in files}
    for lines in rows.values():
        assert len(lines) == len(ref["time"]) + 1     # a header and one row per communication point
    header = " ".join(h for lines in rows.values() for h in lines[0])
    for key in ref:
        if key != "time":
            inst, var = key.split(".")
            assert var in header, f"{host} did not record {key}: {header}"
    # counter.x's last value, to the six digits the hosts write
    last = []
    for f, lines in rows.items():
        names = [h.strip() for h in lines[0]]
        for i, name in enumerate(names):
            if name == "counter::x[REAL]" or (name == "x" and f.name.startswith("counter")):
                last.append(float(lines[-1][i]))
    assert last == [pytest.approx(ref["counter.x"][-1], rel=1e-5, abs=1e-6)]
