"""Fixtures of the ROS 2 transport tests: real rclpy, the emulator as a `wmr-cosim
emulate-hardware --transport ros2` process, DDS on loopback only.

Every test run takes a ROS domain of its own (random in 1-100) and every robot a namespace of its
own (/wmr_test_<pid>_<n>), so parallel runs on one machine never see each other's topics; the
DDS profile is wmr-cosim's loopback-only profile, set by our code (configure_dds) in the test
process and in every emulator process, never left to the environment. Before a test uses a
robot, the robot process's sockets are checked to be bound within 127.0.0.0/8.
"""
from __future__ import annotations

import itertools
import os
import random
import subprocess
import sys

import pytest

from tests.hil.conftest import ROOT, first_line_with

rclpy = pytest.importorskip("rclpy", reason="needs ROS 2's rclpy: pip install 'wmr-cosim[ros2]'")

from wmr_cosim.components import hil_ros2 as r2  # noqa: E402

r2.import_rclpy("tests")   # and lark, quietly (its DeprecationWarning is an error here)

#: this test run's ROS domain (ROS_DOMAIN_ID) and robot namespaces
DOMAIN = random.SystemRandom().randint(1, 100)
_names = itertools.count(1)


def new_namespace() -> str:
    return f"/wmr_test_{os.getpid()}_{next(_names)}"


def check_loopback(pid: int) -> list:
    """The UDP/TCP sockets of process ``pid``; fails the test if one is bound outside 127/8."""
    addrs = r2.bound_addresses(r2.socket_inodes(pid))
    assert addrs, f"process {pid} has no UDP socket: is it a DDS participant?"
    assert r2.off_loopback(addrs) == [], f"DDS sockets beyond loopback: {addrs}"
    return addrs


class Robot:
    """One emulator process: its namespace, domain and process."""

    def __init__(self, proc: subprocess.Popen, namespace: str, domain: int, first_line: str):
        self.proc, self.namespace, self.domain, self.first_line = proc, namespace, domain, first_line

    def params(self, **kw) -> dict:
        """RemotePlant parameters that point at this robot."""
        return {"transport": "ros2", "ros_domain_id": self.domain, "ros_namespace": self.namespace, **kw}

    def stop(self) -> str:
        """SIGTERM; the rest of its stdout (its counters line)."""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate(timeout=5)
        return out


@pytest.fixture
def ros_robot():
    """Factory of `emulate-hardware --transport ros2` processes; returns a :class:`Robot`."""
    made: list[Robot] = []

    def spawn(*args: str, namespace: str | None = None, domain: int = DOMAIN, duration: float = 120.0) -> Robot:
        ns = namespace if namespace is not None else new_namespace()
        cmd = [sys.executable, "-m", "wmr_cosim.cli", "emulate-hardware", "--transport", "ros2",
               "--ros-domain-id", str(domain), "--ros-namespace", ns, "--duration", str(duration), *args]
        env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "RMW_", "FASTRTPS_", "FASTDDS_"))}
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**env, "PYTHONPATH": str(ROOT)})
        line = first_line_with(proc, "ROS 2 robot emulator at", 30.0)
        if line is not None:
            robot = Robot(proc, ns, domain, line)
            made.append(robot)
            check_loopback(proc.pid)
            return robot
        proc.kill()
        raise AssertionError(f"the ROS 2 emulator did not start: {proc.stderr.read()}")

    yield spawn
    for robot in made:
        robot.stop()
        robot.proc.stderr.close()
