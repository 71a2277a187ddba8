"""Benchmark: the in-process closed loop (no FMI), 20 s at h = 1 ms, per controller.

Prints wall time and real-time factor; the master's benchmark compares against these.
"""
import time

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate
from wmr_cosim.components.controllers import CONTROLLERS
from wmr_cosim.components.disturbances import paper_disturbance
from wmr_cosim.components.plant import WmrPlant
from wmr_cosim.components.trajectories import TrajectoryParams


def main():
    traj = TrajectoryParams().build()
    for name, cls in CONTROLLERS.items():
        ctrl = cls()
        plant = WmrPlant(plant_params_on_reference(traj))
        t0 = time.perf_counter()
        simulate(traj, ctrl, plant, paper_disturbance(), h=1e-3, stop_time=20.0)
        wall = time.perf_counter() - t0
        print(f"in-process loop {name:5s}: {wall:6.3f} s wall for 20 s simulated "
              f"({20.0 / wall:6.1f}x real time, {wall / 20000 * 1e6:6.1f} us/step)")


if __name__ == "__main__":
    main()
