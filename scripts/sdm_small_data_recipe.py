"""Which SDM recipe for ~150 linear / ~80 angular rows (the size of the shipped CFD data)?

Judged where the truth is known: tables of the stand-in hull_drag of that size, test on 3,000 + 3,000
held-out rows. Usage: python scripts/sdm_small_data_recipe.py OUT_DIR (docs/cfd.md has the result).
"""
import json
import sys
import time
from pathlib import Path

import numpy as np, pandas as pd, torch
from corl_warp import model_from_effects
from corl_warp.cfd.drag_errors import model_wrench
from corl_warp.cfd.sample import sample_velocities
from corl_warp.cfd.symmetry import mirror_table
from corl_warp.sdm.train import SDMTrainConfig, train_sdm
torch.set_num_threads(1)
OUT = Path(sys.argv[1]); OUT.mkdir(parents=True, exist_ok=True)
COLS = ["Fx","Fy","Fz","Mx","My","Mz"]
hd = model_from_effects(["hull_drag"])
def table(kind, n, seed):
    nu = sample_velocities(kind, n, seed); w,_ = model_wrench(hd, nu)
    df = pd.DataFrame(nu, columns=list("uvwpqr")); df[COLS] = w; df["kind"] = kind; return df
lin, ang = table("linear", 150, 0), table("angular", 80, 1)
test = pd.concat([table("linear", 3000, 10), table("angular", 3000, 11)])
nu_t = torch.tensor(test[list("uvwpqr")].to_numpy(), dtype=torch.float32)
ref = test[COLS].to_numpy()
res = {}
for name, mirror, cfg in [
    ("paper 2x1024 relu", False, SDMTrainConfig(progress=False, device="cpu")),
    ("paper + mirror x8", True, SDMTrainConfig(progress=False, device="cpu")),
    ("2x256 tanh + mirror, 400 ep", True, SDMTrainConfig(hidden=(256,256), activation="tanh", epochs=400, lr_angular=1e-3, progress=False, device="cpu")),
]:
    t0 = time.time()
    L, A = (mirror_table(lin,(0,1,2)), mirror_table(ang,(0,1,2))) if mirror else (lin, ang)
    r = train_sdm(L.drop(columns="mirror", errors="ignore"), A.drop(columns="mirror", errors="ignore"), str(OUT / f"{len(res)}.pt"), cfg)
    with torch.no_grad(): p = r.model(nu_t).double().numpy()
    e = p - ref
    lin_rows = slice(0, 3000); ang_rows = slice(3000, 6000)
    out = {"rows": [len(L), len(A)], "F_rmse_lin": float(np.sqrt((e[lin_rows,:3]**2).sum(1).mean())),
           "F_scale_lin": float(np.sqrt((ref[lin_rows,:3]**2).sum(1).mean())),
           "M_rmse_ang": float(np.sqrt((e[ang_rows,3:]**2).sum(1).mean())),
           "M_scale_ang": float(np.sqrt((ref[ang_rows,3:]**2).sum(1).mean())), "s": round(time.time()-t0)}
    res[name] = out; print(name, out, flush=True)
json.dump(res, open(OUT / "result.json", "w"), indent=1)
