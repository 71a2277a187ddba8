"""HIL runs report their link and their deadlines; the emulator paces itself and stops cleanly."""
from __future__ import annotations

import json
import signal
import tomllib

import numpy as np
import pytest

from wmr_cosim.components import hil
from wmr_cosim.cli import main
from wmr_cosim.master.system import load_system
from tests.hil.conftest import ROOT, system_file


def _plant_params():
    with open(ROOT / "systems" / "iafc_circle.toml", "rb") as f:
        return tomllib.load(f)["instances"]["plant"]["parameters"]


def test_every_hil_run_summary_has_the_link_counters(hil_fmus, tmp_path, emulator, capsys):
    from wmr_cosim.hil.emulator import make_params

    emu = emulator(params=make_params(_plant_params()), lockstep=True)
    port = emu.address[1]
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="hil.csv", stop=0.5,
                       plant={"port": port})
    js = tmp_path / "hil.json"
    assert main(["run", str(path), "--summary", str(js)]) == 0
    err = capsys.readouterr().err
    link = json.loads(js.read_text())["links"]["plant"]
    # the counters are read from the FMU, not from recorded columns (none are recorded here)
    assert link["endpoint"] == f"udp://127.0.0.1:{port}" and link["mode"] == "lockstep"
    assert link["steps"] == 500 and link["local_port"] > 0
    assert set(link["counters"]) == set(hil.COUNTERS)
    assert link["counters"]["replies"] == 501 and link["counters"]["stale"] == 0 and link["stale_fraction"] == 0
    rtt = link["rtt"]
    assert 0 < rtt["p50"] <= rtt["p99"] <= rtt["p99.9"] <= rtt["max"] + 1e-6 and rtt["mean"] > 0
    assert link["hw_time"] == pytest.approx(0.5)
    assert f"link plant (udp://127.0.0.1:{port}, lockstep): replies 501, lost 0, stale 0 (0.00 % of steps)" in err
    assert "round trip p50" in err


def test_a_lost_link_still_reports_its_counters(hil_fmus, tmp_path, emulator, capsys):
    from wmr_cosim.hil.emulator import make_params

    emu = emulator(params=make_params(_plant_params()), lockstep=True, disconnect_at=0.2)
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="cut.csv", stop=2.0,
                       plant={"port": emu.address[1], "link_timeout": 0.1, "reply_timeout": 0.005})
    js = tmp_path / "cut.json"
    assert main(["run", str(path), "--summary", str(js)]) == 2
    err = capsys.readouterr().err
    s = json.loads(js.read_text())
    assert s["ended"] == "error" and "link to hardware at udp://127.0.0.1" in s["error"]
    assert 199 <= s["steps"] < 300
    c = s["links"]["plant"]["counters"]
    assert c["replies"] >= 200 and c["lost"] > 0 and c["stale"] > 0
    assert "link plant (" in err and "lost" in err


@pytest.mark.parametrize("sig, said", [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "Ctrl-C")])
def test_the_emulator_reports_its_counters_and_exits_cleanly(emulator_process, tmp_path, sig, said):
    js = tmp_path / "emu.json"
    proc, port = emulator_process("--lockstep", "--summary", str(js), duration=60.0)
    link = hil.HilLink(hil.HilParams(port=port), tuple([0.0] * 16))
    try:
        link.connect(0.0)
        for k in range(20):
            link.step(k * 1e-3, 1e-3, (0.1, 0.1, 0.0, 0.0))
    finally:
        link.close()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=10.0)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    last = out.strip().splitlines()[-1]
    assert last.startswith(f"wmr-cosim: emulator stopped ({said}): ") and "commands 20" in last
    assert "lockstep turnaround p50" in last
    s = json.loads(js.read_text())
    assert s["stopped_by"] == said and s["mode"] == "lockstep" and s["address"] == f"udp://127.0.0.1:{port}"
    assert s["counters"]["commands"] == 20 and s["counters"]["steps"] == 20
    assert s["turnaround"]["n"] == 20 and s["scheduling"]["policy"] in ("SCHED_FIFO", "normal")


def test_a_paced_run_against_the_spinning_lockstep_emulator_equals_the_all_fmu_run(hil_fmus, tmp_path,
                                                                                 emulator_process):
    # The emulator process spins before the commands it expects (the master is paced, so they
    # come 1 ms apart) and runs at real-time priority when allowed: the values do not change.
    js = tmp_path / "emu.json"
    proc, port = emulator_process("--lockstep", "--params-from", str(ROOT / "systems" / "iafc_circle.toml"),
                                  "--summary", str(js))
    stop = 0.5
    ref = load_system(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="fmu.csv", stop=stop)).run(progress=False)
    system = load_system(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="hil.csv", stop=stop,
                                     plant={"port": port}))
    res = system.run(progress=False, realtime=1.0)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=10.0)
    assert proc.returncode == 0
    assert max(float(np.max(np.abs(res[n] - ref[n]))) for n in ref.dtype.names) == 0.0
    st = system.stats
    assert st.links["plant"]["counters"]["replies"] == 501 and st.pacing["releases"] == 500
    e = json.loads(js.read_text())
    print(f"paced lockstep: lateness {st.pacing['lateness']}, round trip {st.links['plant']['rtt']}, "
          f"emulator turnaround {e['turnaround']}, caught spinning {e['counters']['caught_spinning']}")
    assert e["counters"]["steps"] == 500 and e["turnaround"]["n"] == 500 and e["spin"] > 0


def test_the_realtime_emulator_reports_its_tick_lateness(hil_fmus, tmp_path, emulator_process):
    js = tmp_path / "emu.json"
    proc, port = emulator_process("--params-from", str(ROOT / "systems" / "iafc_circle.toml"), "--summary", str(js))
    system = load_system(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="rt.csv", stop=1.0,
                                     plant={"port": port, "mode": "realtime"}))
    system.run(progress=False, realtime=1.0)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=10.0)
    e = json.loads(js.read_text())
    link = system.stats.links["plant"]
    print(f"real time: stale {link['counters']['stale']}, emulator tick lateness {e['tick_lateness']}")
    assert e["mode"] == "realtime" and e["tick_lateness"]["n"] >= 900 and e["turnaround"]["n"] == 0
    assert link["mode"] == "realtime" and link["counters"]["replies"] > 900
    assert 0 <= link["stale_fraction"] <= 1
