"""Write the vehicles' USD files (run: python scripts/build_assets.py):

- corl_warp/assets/usd/reference_auv.usda, the reference vehicle (docs/spec/vehicle.md);
- corl_warp/assets/usd/bluerov2_heavy.usda, a BlueROV2 Heavy (8 thrusters) from published figures.

This script is the only place in the code where the vehicles' figures are written down (with their
sources). Everything else reads them from the USD.
"""

from __future__ import annotations

import math

import numpy as np

from corl_warp.assets import BLUEROV2_HEAVY, REFERENCE_VEHICLE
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

# --------------------------------------------------------------------------- BlueROV2 Heavy
# M. von Benzon, F. F. Sorensen, E. Uth, J. Jouffroy, J. Liniger, S. Pedersen, "An Open-Source
# Benchmark Simulator: Control of a BlueROV2 Underwater Robot", J. Mar. Sci. Eng. 10 (2022) 1898,
# Table 2 and Table A1. Their frames are NED (body x forward, y right, z down); ours are x forward,
# y left, z up, so body vectors map by F = diag(1, -1, -1).
F = np.diag([1.0, -1.0, -1.0])
BLUEROV_MASS = 13.5  # [kg]
BLUEROV_VOLUME = 0.0134  # [m^3] displaced
BLUEROV_INERTIA = (0.26, 0.23, 0.37)  # [kg m^2] Ix, Iy, Iz about the COM
BLUEROV_WATER = 1000.0  # [kg/m^3] and g = 9.82 m/s^2, the figures the paper uses
BLUEROV_GRAVITY = 9.82
BLUEROV_COB_NED = (0.0, 0.0, -0.01)  # [m] r_b, 1 cm above the COM (r_g = 0: the COM is the body origin)
# Blue Robotics' BlueROV2 Heavy specification: 457 x 575 x 254 mm (length x width x height); the hull
# mesh is a box-like superellipsoid filling it (the frame is open: its displaced volume is the one above).
BLUEROV_EXTENTS = (0.457, 0.575, 0.254)

# Table A1: thruster i sits at J(a_i) r0 and pushes along J(b_i) e0, J(x) the rotation by x about z.
# Horizontal: r0 = (0.156, 0.111, 0.085) m, e0 = (1, -1, 0)/sqrt(2), a = (0, 5.05, 1.91, pi);
# b = (0, pi/2, 3 pi/2, pi) (the table prints 3 pi/4 for thruster 3, which would point it straight
# sideways, (0, 1, 0); the vectored layout, and the other three thrusters, need 3 pi/2).
# Vertical: r0 = (0.120, 0.218, 0) m, g = (0, 4.15, 1.01, pi), all pushing along NED -z (up).
H_R0, H_E0 = np.array([0.156, 0.111, 0.085]), np.array([S, -S, 0.0])
H_ALPHA, H_BETA = (0.0, 5.05, 1.91, math.pi), (0.0, math.pi / 2, 3 * math.pi / 2, math.pi)
V_R0, V_GAMMA = np.array([0.120, 0.218, 0.0]), (0.0, 4.15, 1.01, math.pi)
V_E_NED = np.array([0.0, 0.0, -1.0])

# Thrust: Blue Robotics, "T200 Public Performance Data 10-20V, September 2019", sheet 16 V (the sheet
# nearest a charged 4S pack: 16.8 V full, 14.8 V nominal). PWM 1100..1900 us, 1500 neutral; command
# a = (PWM - 1500) / 400. Maxima 5.25 kgf forward (1900 us), 4.07 kgf reverse (1100 us); no thrust
# within 1472..1528 us (dead band 28 / 400 = 0.07). Interior points of the sheet [us, kgf]:
T200_KGF = 9.80665  # [N per kgf]
T200_MAX_FWD_KGF, T200_MAX_REV_KGF = 5.25, 4.07
T200_DEAD_BAND = 28.0 / 400.0
T200_POINTS = ((1300.0, -1.437887), (1460.0, -0.068039), (1540.0, 0.077111), (1700.0, 1.823440))


def t200_exponent() -> float:
    """The exponent e of the thrust curve max * ((|a| - d) / (1 - d))^e (docs/spec/vehicle.md) that
    fits the T200 points above in least squares, with the maxima and dead band fixed: 1.36."""
    from scipy.optimize import minimize_scalar

    def sse(e):
        r = 0.0
        for pwm, kgf in T200_POINTS:
            a = (pwm - 1500.0) / 400.0
            s = (abs(a) - T200_DEAD_BAND) / (1.0 - T200_DEAD_BAND)
            top = T200_MAX_FWD_KGF if a > 0 else T200_MAX_REV_KGF
            r += (top * s ** e - abs(kgf)) ** 2
        return r

    return round(float(minimize_scalar(sse, bounds=(1.0, 3.0), method="bounded").x), 2)


def _rz(x: float) -> np.ndarray:
    c, s = math.cos(x), math.sin(x)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def bluerov2_heavy_thrusters() -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, position [m], unit direction), body frame x forward / y left / z up, in von Benzon's
    order (thrusters 1..8 are command slots 0..7)."""
    names = ("front_right_h", "front_left_h", "rear_right_h", "rear_left_h",
             "front_right_v", "front_left_v", "rear_right_v", "rear_left_v")
    ned = [(_rz(a) @ H_R0, _rz(b) @ H_E0) for a, b in zip(H_ALPHA, H_BETA)]
    ned += [(_rz(g) @ V_R0, V_E_NED) for g in V_GAMMA]
    return [(n, np.round(F @ r, 4), F @ e) for n, (r, e) in zip(names, ned)]


def bluerov2_heavy() -> VehicleDef:
    e = t200_exponent()
    thrusters = [ThrusterDef(name, tuple(float(x) for x in r), tuple(float(x) for x in d), dead_band=T200_DEAD_BAND,
                             max_forward=round(T200_MAX_FWD_KGF * T200_KGF, 2),
                             max_reverse=round(T200_MAX_REV_KGF * T200_KGF, 2), exponent=e)
                 for name, r, d in bluerov2_heavy_thrusters()]
    return VehicleDef(
        name="bluerov2_heavy", mass=BLUEROV_MASS, inertia=BLUEROV_INERTIA, volume=BLUEROV_VOLUME,
        cob=tuple(float(x) for x in F @ np.array(BLUEROV_COB_NED)), hull_extents=BLUEROV_EXTENTS,
        thrusters=thrusters, water_density=BLUEROV_WATER, gravity=BLUEROV_GRAVITY, hull_exponent=10.0)


def main() -> None:
    for vd, path in ((REFERENCE_AUV, REFERENCE_VEHICLE), (bluerov2_heavy(), BLUEROV2_HEAVY)):
        out = write_vehicle_usd(vd, path)
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
