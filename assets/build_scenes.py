"""Write the shipped scene USDs: assets/usd/reef.usda (field trials) and assets/usd/tank.usda.

    python assets/build_scenes.py [--seed 0] [--out assets/usd]

Deterministic by seed; each file stays well under 3 MB.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corl_warp.scenes.reef import write_reef_usd, write_tank_usd


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="reef seed (terrain, corals, rocks)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "usd")
    args = ap.parse_args(argv)
    for p in (write_reef_usd(args.out / "reef.usda", seed=args.seed), write_tank_usd(args.out / "tank.usda")):
        print(f"wrote {p} ({p.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
