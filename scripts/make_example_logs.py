"""Make the example logs of docs/diagnosis.md: a "true" vehicle with a water current and quadratic drag.

    python scripts/make_example_logs.py        # writes corl_warp/assets/examples/logs/*.csv and truth.toml

The truth is the reference AUV with linear and quadratic drag, added mass and a current of
(0.15, -0.08, 0) m/s; ``nominal.toml`` (shipped beside the logs) is what a user might start
from: placeholder linear drag and the same added mass, no quadratic drag, no current. Trials are
random step sequences and multisines of the body wrench (corl_warp.sysid.trials.excitation_trials)
logged at 25 Hz with realistic sensor noise (5 mm, 5 mm/s, 3 mrad/s, 2 mrad); values are rounded
far below the noise so that the CSV files stay small.
"""

from __future__ import annotations


TRUTH = [
    "buoyancy",
    ("linear_drag", {"d": [20.0, 35.0, 65.0, 1.5, 3.0, 2.5]}),
    ("quadratic_drag", {"c": [40.0, 70.0, 140.0, 1.0, 2.5, 3.0]}),
    ("added_mass", {"m_a": [8.0, 15.0, 25.0, 0.2, 0.5, 0.5]}),
    ("current", {"v_c": [0.15, -0.08, 0.0]}),
]
DT = 0.04  # [s] 25 Hz logs
SUBSTEPS = 4  # physics step 0.01 s
DURATION = 40.0  # [s] per trial
DECIMALS = {"t": 4, "x": 5, "y": 5, "z": 5, "qx": 7, "qy": 7, "qz": 7, "qw": 7, "u": 6, "v": 6, "w": 6,
            "p": 6, "q": 6, "r": 6}


def main() -> None:
    import numpy as np
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from corl_warp.assets import EXAMPLE_LOGS, EXAMPLE_TRUTH_MODEL
    from corl_warp.io.logs import write_log
    from corl_warp.model import model_from_effects
    from corl_warp.sysid.trials import excitation_trials

    truth = model_from_effects(TRUTH)
    truth.description = "the truth behind assets/examples/logs (make_example_logs.py): current and quadratic drag"
    truth.save(EXAMPLE_TRUTH_MODEL)
    for path, kind, seed in zip(EXAMPLE_LOGS, ("steps", "multisine"), (11, 12)):
        name = path.stem
        df = excitation_trials(truth, n_trials=2, duration=DURATION, kind=kind, seed=seed, dt=DT,
                               substeps=SUBSTEPS, device="cpu")["excitation"]
        df["trial"] = [f"{name}{k}" for k in df["trial"].str[-1]]
        for col, dec in DECIMALS.items():
            df[col] = df[col].round(dec)
        q = df[["qx", "qy", "qz", "qw"]].to_numpy()
        df[["qx", "qy", "qz", "qw"]] = np.round(q / np.linalg.norm(q, axis=1, keepdims=True), 7)
        cmd = [c for c in df.columns if c.startswith("cmd")]
        df[cmd] = df[cmd].round(5)
        path = write_log(df, path)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {len(df)} rows)")


if __name__ == "__main__":
    main()
