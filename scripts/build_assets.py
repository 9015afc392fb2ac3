"""Write the reference vehicle's USD, corl_warp/assets/usd/reference_auv.usda (run: python scripts/build_assets.py).

The reference vehicle's figures are those of docs/spec/vehicle.md; this script is the only
place in the code where they are written down. Everything else reads them from the USD.
"""

from __future__ import annotations

import math

from corl_warp.assets import REFERENCE_VEHICLE
from corl_warp.scenes.authoring import ThrusterDef, VehicleDef, write_vehicle_usd

S = math.sqrt(0.5)

REFERENCE_AUV = VehicleDef(
    name="reference_auv",
    mass=25.90,
    inertia=(0.4317, 1.1439, 1.4029),
    volume=0.025977,
    cob=(0.0, 0.0, 0.01),
    hull_extents=(0.70, 0.40, 0.20),
    thrusters=[
        ThrusterDef("drive_left", (-0.4127, 0.1506, -0.0889), (1.0, 0.0, 0.0)),
        ThrusterDef("drive_right", (-0.4127, -0.1506, -0.0889), (1.0, 0.0, 0.0)),
        ThrusterDef("rear_left", (-0.3030, 0.1461, -0.1587), (0.0, S, S)),
        ThrusterDef("rear_right", (-0.3030, -0.1461, -0.1587), (0.0, -S, S)),
        ThrusterDef("front_left", (0.0585, 0.1461, -0.0540), (0.0, S, -S)),
        ThrusterDef("front_right", (0.0585, -0.1461, -0.0540), (0.0, -S, -S)),
    ],
)


def main() -> None:
    out = write_vehicle_usd(REFERENCE_AUV, REFERENCE_VEHICLE)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
