"""Baked SDM accuracy: grid sizes against the MLP and against the coupled reference data.

    python benchmarks/bench_baked_accuracy.py
"""
import numpy as np, torch, warp as wp
wp.config.log_level = wp.LOG_WARNING
torch.set_num_threads(1)
from corl_warp import Simulator, model_from_effects
from corl_warp.assets import COUPLED_TABLE, REFERENCE_SDM
from corl_warp.io.tables import read_wrench_table
t = read_wrench_table(COUPLED_TABLE)
nu = t[list("uvwpqr")].to_numpy(); ref = t[["Fx","Fy","Fz","Mx","My","Mz"]].to_numpy()
out = {}
for mode, g in (("torch", 64), ("baked", 32), ("baked", 64), ("baked", 128)):
    m = model_from_effects([("sdm", {"weights": str(REFERENCE_SDM), "mode": mode, "grid": g})])
    out[(mode, g)] = Simulator(m, num_worlds=len(nu), device="cpu", check_every=0).hydro_wrench(nu)
mlp = out[("torch", 64)]
for k, w in out.items():
    d = w - mlp
    fe = np.linalg.norm(w[:, :3] - ref[:, :3], axis=1); me = np.linalg.norm(w[:, 3:] - ref[:, 3:], axis=1)
    print(k, "vs MLP: force RMS %.4f N max %.4f N, moment RMS %.5f max %.4f N m | vs data: force RMSE %.3f, moment RMSE %.4f" % (
        np.sqrt(np.mean(np.sum(d[:, :3]**2, 1))), np.abs(d[:, :3]).max(), np.sqrt(np.mean(np.sum(d[:, 3:]**2, 1))), np.abs(d[:, 3:]).max(),
        np.sqrt(np.mean(fe**2)), np.sqrt(np.mean(me**2))), flush=True)
