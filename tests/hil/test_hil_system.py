"""RemotePlant built as an FMU, in the master's closed loop against the emulator (loopback)."""
from __future__ import annotations

import socket
import time
import tomllib

import numpy as np
import pytest

from wmr_cosim.components import hil
from wmr_cosim.components.plant import PLANT_INPUTS, PLANT_OUTPUTS
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system
from tests.hil.conftest import ROOT, system_file

COUNTERS = [f"hil_{c}" for c in hil.COUNTERS]


def _plant_params():
    with open(ROOT / "systems" / "iafc_circle.toml", "rb") as f:
        return tomllib.load(f)["instances"]["plant"]["parameters"]


def test_hil_system_differs_only_in_the_plant_block():
    docs = []
    for name in ("iafc_circle.toml", "iafc_circle_hil.toml"):
        with open(ROOT / "systems" / name, "rb") as f:
            docs.append(tomllib.load(f))
    plain, hil_doc = docs
    assert hil_doc["instances"]["plant"]["fmu"].endswith("RemotePlant.fmu")
    # Its own results file: a HIL run never overwrites the all-FMU results.
    assert hil_doc["system"]["output"] == "../results/iafc_circle_hil.csv"
    assert plain["system"]["output"] != hil_doc["system"]["output"]
    assert hil_doc["system"]["name"] == "iafc_circle_hil"
    for doc in docs:
        del doc["instances"]["plant"]
        del doc["system"]["output"], doc["system"]["name"]
    assert plain == hil_doc


def test_remote_plant_has_the_wmr_plant_interface(hil_fmus):
    from fmpy import read_model_description

    def interface(name):
        md = read_model_description(str(hil_fmus / f"{name}.fmu"))
        return [(v.name, v.causality, v.unit) for v in md.modelVariables if v.causality in ("input", "output")]

    assert interface("RemotePlant") == interface("WmrPlant")
    assert [n for n, c, _ in interface("RemotePlant") if c == "output"] == list(PLANT_OUTPUTS)
    assert [n for n, c, _ in interface("RemotePlant") if c == "input"] == list(PLANT_INPUTS)


def _run(path, **kw):
    return load_system(path).run(progress=False, **kw)


def test_lockstep_against_the_emulator_equals_the_all_fmu_run(hil_fmus, tmp_path, emulator):
    from wmr_cosim.hil.emulator import make_params

    emu = emulator(params=make_params(_plant_params()), lockstep=True)
    stop = 5.0
    ref = _run(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="fmu.csv", stop=stop))
    t0 = time.perf_counter()
    res = _run(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="hil.csv", stop=stop,
                           plant={"port": emu.address[1]}))
    wall = time.perf_counter() - t0
    assert res.dtype.names == ref.dtype.names and len(res) == len(ref) == 5001
    worst = max(float(np.max(np.abs(res[n] - ref[n]))) for n in ref.dtype.names)
    print(f"lockstep HIL vs all-FMU, {stop:g} s at 1 ms: max |difference| = {worst:.3e} "
          f"({wall:.2f} s wall, emulator: {emu.stats.summary()})")
    assert worst <= 1e-9
    assert emu.stats.steps == 5000 and emu.stats.malformed == 0


def test_lockstep_summary_under_loss_adds_up(hil_fmus, tmp_path, emulator):
    """Issue 25: with 5 % loss, sampled FMU timing put 56.46 s inside the FMUs of a 54.22 s loop
    and the overhead at 0.0. A lost datagram costs a retry timeout, so the link's call time is
    heavy-tailed: a system with a hardware link is timed on every call."""
    from wmr_cosim.hil.emulator import make_params

    emu = emulator(params=make_params(_plant_params()), lockstep=True, loss=5.0, seed=3)
    system = load_system(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="loss.csv", stop=1.0,
                                     plant={"port": emu.address[1]}))
    res = system.run(progress=False)
    st = system.stats
    d = st.to_dict()
    retries = d["links"]["plant"]["counters"]["retries"]
    print(f"lockstep, 5 % loss, 1 s: loop {st.loop_time:.3f} s, inside FMUs {st.fmu_time:.3f} s, "
          f"overhead {st.overhead:.3f} s, retries {retries}")
    assert len(res) == 1001 and retries > 0
    assert d["fmu_time_stride"] == 1
    assert 0.0 < st.fmu_time <= st.loop_time
    assert st.fmu_time_by_instance["plant"] == pytest.approx(d["times"]["fmu"] - sum(
        v for k, v in st.fmu_time_by_instance.items() if k != "plant"), rel=1e-12)
    assert 0.0 < st.overhead == pytest.approx(st.loop_time - st.fmu_time, rel=1e-9)
    assert "every call timed" in st.summary()[1]


@pytest.mark.slow
def test_realtime_with_10_percent_loss_still_tracks_the_circle(hil_fmus, tmp_path, emulator_process):
    stop = 5.0
    proc, port = emulator_process("--loss", "10", "--seed", "1",
                                  "--params-from", str(ROOT / "systems" / "iafc_circle.toml"))
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="rt.csv", stop=stop,
                       plant={"port": port, "mode": "realtime"})
    text = path.read_text().replace('fmu = "' + str(hil_fmus / "RemotePlant.fmu") + '"',
                                    'fmu = "' + str(hil_fmus / "RemotePlant.fmu") + '"\nrecord = '
                                    + str(list(PLANT_OUTPUTS) + COUNTERS + ["hil_rtt"]).replace("'", '"'))
    path.write_text(text)
    system = load_system(path)
    res = system.run(progress=False, realtime=1.0)
    ref = _run(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="ref.csv", stop=stop))
    after = res["time"] >= 1.0
    err = np.hypot(res["controller.e_x"], res["controller.e_y"])[after]
    ref_err = np.hypot(ref["controller.e_x"], ref["controller.e_y"])[ref["time"] >= 1.0]
    last = res[-1]
    counts = {c[4:]: int(last[f"plant.{c}"]) for c in COUNTERS}
    rtt = res["plant.hil_rtt"][after]
    print(f"real time, 10 % loss each way, {stop:g} s: position error mean {1e3 * err.mean():.2f} mm, "
          f"max {1e3 * err.max():.2f} mm (all-FMU: mean {1e3 * ref_err.mean():.3f} mm); counts {counts}; "
          f"round trip median {1e3 * np.median(rtt):.3f} ms; master overruns {system.stats.overruns}")
    assert len(res) == 5001
    assert counts["lost"] > 0.05 * 5000 and counts["stale"] > 0 and counts["replies"] > 0.7 * 5000
    # Still on the 1 m circle, to a few centimetres (the stale measurements and the link's
    # extra sample of delay cost accuracy; the exact figure depends on the machine's load).
    assert err.mean() < 0.03 and err.max() < 0.1
    radius = np.hypot(res["plant.x"], res["plant.y"])[after]
    assert np.all(np.abs(radius - 1.0) < 0.1)
    assert counts["malformed"] == counts["bad_version"] == 0


def test_disconnection_mid_run_stops_cleanly_with_partial_results(hil_fmus, tmp_path, emulator):
    from wmr_cosim.hil.emulator import make_params

    emu = emulator(params=make_params(_plant_params()), lockstep=True, disconnect_at=0.5)
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="cut.csv", stop=3.0,
                       plant={"port": emu.address[1], "link_timeout": 0.2, "reply_timeout": 0.01})
    system = load_system(path)
    t0 = time.perf_counter()
    with pytest.raises(SimulationError) as e:
        system.run(progress=False)
    msg = str(e.value)
    print(f"after {time.perf_counter() - t0:.2f} s: {msg}")
    assert time.perf_counter() - t0 < 5.0
    assert "instance 'plant'" in msg and "link to hardware at udp://127.0.0.1" in msg
    # a failed run's rows are in NAME.partial.csv; NAME.csv is only ever a finished run's
    assert "lost" in msg and "zero torque" in msg and "cut.partial.csv" in msg
    assert e.value.instance == "plant" and e.value.results_path == tmp_path / "cut.partial.csv"
    assert not (tmp_path / "cut.csv").exists()
    times = np.loadtxt(tmp_path / "cut.partial.csv", delimiter=",", skiprows=1, usecols=0)
    # every step up to the cut is on disk: the emulator's last reply ended at t = 0.5 - h,
    # then the FMU held that measurement for a few steps until the link timed out
    print(f"results on disk from t = {times[0]:g} to {times[-1]:g} s ({len(times)} rows)")
    assert times[0] == 0.0 and 0.499 <= times[-1] < 0.6
    np.testing.assert_allclose(np.diff(times), 1e-3, rtol=0, atol=1e-12)
    assert emu.stats.disconnected


def test_malformed_packets_to_the_fmu_port_are_dropped_and_counted(hil_fmus, tmp_path_factory, emulator):
    from fmpy import extract, read_model_description

    from tests.fmus.conftest import FmuRun

    emu = emulator(lockstep=True)
    unzip = tmp_path_factory.mktemp("unzip_remote")
    path = str(hil_fmus / "RemotePlant.fmu")
    unpacked = {"RemotePlant": (extract(path, unzipdir=str(unzip)), read_model_description(path))}
    r = FmuRun(unpacked, "RemotePlant", instance="remote", params={"port": emu.address[1]})
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        ints = lambda names: r.fmu.getInteger([r.vars[n].valueReference for n in names])  # noqa: E731
        (port,) = ints(["hil_local_port"])
        assert port > 0
        good = hil.pack_measurement(1, 10**6, 0, 0.0, [5.0] * 16)
        bad = [b"", b"garbage!" * 3, b"XXXX" + good[4:], good[:4] + b"\x03" + good[5:], good[:-8],
               good[:32] + b"\xff" * 8 + good[40:]]   # the last: a NaN value
        for k in range(2):
            for data in bad:   # from the endpoint's port, so that they get past the address check
                emu.sock.sendto(data, ("127.0.0.1", port))
            junk.sendto(good, ("127.0.0.1", port))     # from elsewhere: foreign
            r.set(tau_r=1.0, tau_l=0.5)
            r.step(1e-3)
        malformed, bad_version, replies, foreign = ints(["hil_malformed", "hil_bad_version", "hil_replies",
                                                         "hil_foreign"])
        assert (malformed, bad_version, replies, foreign) == (10, 2, 3, 2)
        assert 5.0 not in r.get(PLANT_OUTPUTS)
        assert r.get(["x"]) == [emu.plant.outputs().x]
        warnings = [m for s, m in r.logs if s == 1]
        assert any("bad magic" in m for m in warnings) and any("version 3" in m for m in warnings)
    finally:
        junk.close()
        r.close()
    assert any("malformed 10" in m for _, m in r.logs)   # the summary at terminate


def test_no_hardware_makes_the_first_step_fail_with_a_clear_message(hil_fmus, tmp_path):
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="none.csv", stop=1.0,
                       plant={"port": port, "link_timeout": 0.1, "connect_timeout": 0.5})
    with pytest.raises(SimulationError, match=f"no reply from hardware at udp://127.0.0.1:{port}.*emulate-hardware"):
        load_system(path).run(progress=False)


def test_cli_rejects_bad_fault_values(capsys):
    from wmr_cosim.cli import main

    assert main(["emulate-hardware", "--port", "0", "--loss", "150"]) == 2
    assert "loss must be a percentage" in capsys.readouterr().err
    assert main(["emulate-hardware", "--port", "0", "--set", "nonsense=1"]) == 2
    assert "no parameter 'nonsense'" in capsys.readouterr().err
