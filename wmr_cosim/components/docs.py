"""Generate docs/parameters.md from the parameter dataclasses (defaults are written only once).

Run ``python -m wmr_cosim.components.docs`` after changing a parameter; a test checks the file is current.
"""
from __future__ import annotations

import sys
from pathlib import Path

from .controllers import AfcParams, DobParams, FlParams, IafcParams, RacParams
from .disturbances import DisturbanceParams
from .fuzzy import FuzzyInertiaParams
from .hil import HilParams
from .parameters import markdown_table
from .plant import WmrParams
from .trajectories import TrajectoryParams

SECTIONS = [
    ("WMR plant (`WmrPlant`)", WmrParams),
    ("Trajectory (`Trajectory`)", TrajectoryParams),
    ("Disturbance (`Disturbance`)", DisturbanceParams),
    ("IAFC: RAC + AFC with fuzzy IN (`IafcController`)", IafcParams),
    ("AFC with fixed IN (`AfcController`)", AfcParams),
    ("Fierro & Lewis (`FlController`)", FlParams),
    ("RAC with computed torque, no compensation (`RacController`)", RacParams),
    ("RAC with disturbance observer (`DobController`)", DobParams),
    ("Fuzzy IN estimator (numerics)", FuzzyInertiaParams),
    ("Hardware link (`RemotePlant`, with every `WmrPlant` output; see docs/hil.md)", HilParams),
]


def render() -> str:
    parts = ["# Parameters\n",
             "Generated from the parameter dataclasses in `components/` by `python -m wmr_cosim.components.docs`;"
             " every FMU registers the same names, defaults and units.\n"]
    for title, cls in SECTIONS:
        parts.append(f"## {title}\n\n{markdown_table(cls)}\n")
    return "\n".join(parts)


def main(argv=None) -> int:
    out = Path(argv[0] if argv else "docs/parameters.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
