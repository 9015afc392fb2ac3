"""Write the shipped scene USDs: reef.usda (field trials) and tank.usda, in corl_warp/assets/usd/.

    python scripts/build_scenes.py [--seed 0] [--out corl_warp/assets/usd]

Deterministic by seed; each file stays well under 3 MB.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corl_warp.assets import REEF_SCENE
from corl_warp.scenes.reef import write_reef_usd, write_tank_usd


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="reef seed (terrain, corals, rocks)")
    ap.add_argument("--out", type=Path, default=REEF_SCENE.parent)
    args = ap.parse_args(argv)
    for p in (write_reef_usd(args.out / "reef.usda", seed=args.seed), write_tank_usd(args.out / "tank.usda")):
        print(f"wrote {p} ({p.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
