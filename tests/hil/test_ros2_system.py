"""RemotePlant with transport = "ros2", built as an FMU, in the master's closed loop against the
emulator node in another process (DDS on loopback; tests/hil/ros2_fixtures.py)."""
from __future__ import annotations

import time
import tomllib

import numpy as np
import pytest

from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system
from tests.hil.conftest import ROOT, system_file

pytest.importorskip("rclpy", reason="needs ROS 2's rclpy: pip install 'wmr-cosim[ros2]'")

from tests.hil.ros2_fixtures import ros_robot  # noqa: E402,F401

CIRCLE = str(ROOT / "systems" / "iafc_circle.toml")
#: outputs the ROS 2 messages carry as they are (JointState) or through a rotation (the pose)
POSE_AND_WHEELS = ("plant.x", "plant.y", "plant.phi", "plant.theta_r", "plant.theta_l", "plant.dtheta_r",
                   "plant.dtheta_l")


EXAMPLE = ROOT / "examples" / "ros2" / "iafc_circle_ros2.toml"


def _example(tmp_path, fmus, robot, *, stop: float, out: str, **plant):
    """examples/ros2/iafc_circle_ros2.toml with the FMUs of ``fmus``, pointed at ``robot``."""
    import tomli_w

    with open(EXAMPLE, "rb") as f:
        doc = tomllib.load(f)
    for inst in doc["instances"].values():
        inst["fmu"] = str(fmus / inst["fmu"].rsplit("/", 1)[1])
    doc["system"].update(output=str(tmp_path / out), stop=stop)
    doc["instances"]["plant"]["parameters"].update(robot.params(**plant))
    path = tmp_path / f"ros2_{out}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def test_the_example_differs_from_the_hil_system_only_in_the_plant_block():
    docs = []
    for path in (ROOT / "systems" / "iafc_circle_hil.toml", EXAMPLE):
        with open(path, "rb") as f:
            docs.append(tomllib.load(f))
    udp, ros = docs
    assert ros["instances"]["plant"]["parameters"]["transport"] == "ros2"
    for doc in docs:
        del doc["instances"]["plant"], doc["system"]["output"], doc["system"]["name"]
        for inst in doc["instances"].values():
            inst["fmu"] = inst["fmu"].rsplit("/", 1)[1]
    assert udp == ros


def _lockstep_run(hil_fmus, tmp_path, robot, out: str, stop: float, **plant):
    """(the all-FMU run, the run over ROS 2 against ``robot``, the link's summary, wall time)."""
    ref = load_system(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="fmu.csv", stop=stop)).run(
        progress=False)
    t0 = time.perf_counter()
    system = load_system(_example(tmp_path, hil_fmus, robot, stop=stop, out=out, **plant))
    res = system.run(progress=False)
    return ref, res, system.stats.to_dict()["links"]["plant"], time.perf_counter() - t0


@pytest.mark.slow
def test_lockstep_over_ros2_equals_the_all_fmu_run(hil_fmus, tmp_path, ros_robot):
    """Bit for bit, as the UDP lockstep: the emulator publishes the exact heading, position and
    wheel accelerations on ros_sim_state_topic beside the standard messages (docs/hil.md)."""
    robot = ros_robot("--lockstep", "--params-from", CIRCLE)
    stop = 5.0
    ref, res, link, wall = _lockstep_run(hil_fmus, tmp_path, robot, "ros.csv", stop)
    assert len(res) == len(ref) == 5001
    worst = {n: float(np.max(np.abs(res[n] - ref[n]))) for n in ref.dtype.names}
    print(f"lockstep over ROS 2 (sim state) vs all-FMU, {stop:g} s at 1 ms: max |difference| "
          f"{max(worst.values()):.3g} ({wall:.2f} s wall); round trip {link.get('rtt')}")
    for name in ref.dtype.names:
        np.testing.assert_array_equal(res[name], ref[name], err_msg=name)
    assert link["counters"]["replies"] == 5001 and link["counters"]["stale"] == 0
    assert link["endpoint"] == f"ros2://{robot.domain}/{robot.namespace.strip('/')}"
    assert "commands 5003," in robot.stop()


@pytest.mark.slow
def test_lockstep_over_the_standard_messages_follows_the_all_fmu_run(hil_fmus, tmp_path, ros_robot):
    """What a real robot publishes (the host ignores the sim state): not bit for bit (docs/hil.md
    says why: ddtheta is derived, the heading comes as a quaternion): the pose and wheels stay
    within 1e-4 of the all-FMU run over 5 s (the backward-difference accelerations feed the AFC);
    every step answered, none stale."""
    robot = ros_robot("--lockstep", "--params-from", CIRCLE)
    stop = 5.0
    ref, res, link, wall = _lockstep_run(hil_fmus, tmp_path, robot, "std.csv", stop, ros_sim_state_topic="")
    assert len(res) == len(ref) == 5001
    worst = {n: float(np.max(np.abs(res[n] - ref[n]))) for n in ref.dtype.names}
    top = sorted(worst.items(), key=lambda kv: -kv[1])[:4]
    print(f"lockstep over ROS 2 (standard messages) vs all-FMU, {stop:g} s at 1 ms: max |difference| {top} "
          f"({wall:.2f} s wall); round trip {link.get('rtt')}")
    assert max(worst[n] for n in POSE_AND_WHEELS) < 1e-4
    assert max(worst.values()) < 1e-3   # the AFC's torques, through the derived accelerations
    assert 0.0 < max(worst.values())    # derived, not the sim state
    assert link["counters"]["replies"] == 5001 and link["counters"]["stale"] == 0


@pytest.mark.slow
def test_the_robot_killed_mid_run_keeps_the_rows_and_names_the_topic(hil_fmus, tmp_path, ros_robot):
    robot = ros_robot("--lockstep", "--params-from", CIRCLE)
    path = _example(tmp_path, hil_fmus, robot, stop=20.0, out="cut.csv", link_timeout=1.0)
    system = load_system(path)
    import threading

    def kill_later():
        deadline = time.monotonic() + 60
        partial = tmp_path / "cut.partial.csv"
        while time.monotonic() < deadline:   # until rows of the running loop are on disk
            if partial.exists() and partial.read_text().count("\n") > 100:
                break
            time.sleep(0.05)
        robot.proc.kill()

    killer = threading.Thread(target=kill_later, daemon=True)
    killer.start()
    with pytest.raises(SimulationError) as e:
        system.run(progress=False)
    killer.join(5)
    text = str(e.value)
    print(text)
    assert f"link to robot at ros2://{robot.domain}{robot.namespace} lost at t = " in text
    assert f"no new JointState on {robot.namespace}/joint_states" in text and "zero torque commanded" in text
    rows = (tmp_path / "cut.partial.csv").read_text().splitlines()
    assert len(rows) > 10 and not (tmp_path / "cut.csv").exists()
