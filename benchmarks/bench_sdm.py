"""The SDM forward pass (two 3-1024-1024-6 MLPs, summed): fused Warp tile kernel vs torch.

Achieved FLOP/s and the fraction of the GPU's dense peak for the precision used.

    python benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 100000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save, setup_threads, timed  # noqa: E402

from corl_warp.assets import REFERENCE_SDM  # noqa: E402
# dense peak [FLOP/s] of the SXM parts (NVIDIA datasheets); H200 has the H100's compute
PEAK = {"H100": {"fp32": 67e12, "tf32": 495e12, "bf16": 989e12}, "H200": {"fp32": 67e12, "tf32": 495e12, "bf16": 989e12}}


def flops_per_world(folded) -> float:
    f = 0.0
    for net in (folded.lin, folded.ang):
        f += sum(2.0 * w.shape[0] * w.shape[1] for w in net.weights_t)
    return f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--weights", default=str(REFERENCE_SDM))
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--tiles", nargs="*", default=[], metavar="TB,TK,TN,BLOCK[,HOLD]",
                    help="extra CUDA tile configurations of the fused kernel to time (worlds per block, K chunk, "
                         "N chunk, threads per block, and 1 to hold layer 1 in shared memory), in each of "
                         "--tile-precisions")
    ap.add_argument("--tile-precisions", nargs="*", default=["fp32"], choices=("fp32", "tf32", "bf16"))
    ap.add_argument("--precisions", nargs="*", default=["fp32", "tf32", "bf16"], choices=("fp32", "tf32", "bf16"),
                    help="precisions of the fused kernel with the default tiles (CUDA); fp32 is the accuracy reference")
    args = ap.parse_args()

    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    setup_threads(args.device)
    from corl_warp import Simulator, model_from_effects
    from corl_warp.effects.sdm import SDMLaunch
    from corl_warp.effects.sdm_torch import torch_layers, torch_mlp
    from corl_warp.simulator import identity_states

    dev = wp.get_device(args.device)
    tdev = wp.device_to_torch(dev)
    peak = next((v for k, v in PEAK.items() if k in dev.name), None)
    rows = []
    for n in args.worlds:
        rng = np.random.default_rng(0)
        nu = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.uniform(-1.5, 1.5, (n, 3))], 1).astype(np.float32)
        default = SDMLaunch.default(dev)
        default_tile = (*default.tile, default.block_dim, int(default.hold_layer1))
        if dev.is_cuda:
            paths = [("warp_fused", "mlp", prec, default_tile) for prec in dict.fromkeys(["fp32", *args.precisions])]
            paths.append(("warp_baked", "baked", "fp32", None))
            for spec in args.tiles:
                tile = tuple(int(v) for v in spec.split(","))
                tile = tile + (0,) * (5 - len(tile))
                paths += [("warp_fused", "mlp", prec, tile) for prec in args.tile_precisions]
        else:
            paths = [("warp_fused", "mlp", "fp32", None), ("warp_baked", "baked", "fp32", None)] if n <= 4096 else \
                [("warp_baked", "baked", "fp32", None)]
        folded = None
        outputs = {}
        for name, mode, prec, tile in paths:
            try:
                m = model_from_effects([("sdm", {"weights": args.weights, "mode": mode, "precision": prec})])
                eff = m.effect("sdm")
                if tile is not None:
                    eff.set_launch(SDMLaunch(tile[:3], tile[3], bool(tile[4])))
                sim = Simulator(m, num_worlds=n, device=args.device, check_every=0)
                sim.set_states(identity_states(n, nu))
                folded = eff.folded
                t = timed(lambda: eff.apply(sim.newton_model, sim.state_0, sim.hydro_params), args.device,
                          args.repeat)
            except Exception as e:  # a tile configuration that does not fit (shared memory) and the like
                print(f"{name} {prec} tile {tile}: failed ({type(e).__name__}: {str(e)[:200]})", flush=True)
                continue
            row = {"path": name, "precision": prec, "worlds": n, "ms": 1e3 * t}
            if mode == "mlp" and dev.is_cuda:
                row["tile"] = list(tile)
            outputs[len(rows)] = sim.wrench(thrusters=False) if mode == "mlp" else None
            rows.append(row)
            print(f"  {name} {prec} {row.get('tile', '')} {n} worlds: {row['ms']:.3f} ms", flush=True)
        # torch: the same two nets, batched (cuBLAS on CUDA, MKL/OpenBLAS on the CPU)
        x = torch.from_numpy(nu).to(tdev)
        for prec in (["fp32", "tf32", "bf16"] if dev.is_cuda else ["fp32"]):
            dtype = torch.bfloat16 if prec == "bf16" else torch.float32
            nets = [torch_layers(net, tdev, dtype) for net in (folded.lin, folded.ang)]
            xs = x.to(dtype)

            def fwd():
                with torch.inference_mode():
                    return torch_mlp(nets[0], xs[:, :3]) + torch_mlp(nets[1], xs[:, 3:])

            torch.backends.cuda.matmul.allow_tf32 = prec == "tf32"
            t = timed(fwd, args.device, args.repeat)
            torch.backends.cuda.matmul.allow_tf32 = False
            rows.append({"path": "torch", "precision": prec, "worlds": n, "ms": 1e3 * t})
        # accuracy of each fused path against the fp32 fused default (the tests bound that one against torch fp64)
        ref_out = outputs.get(next((i for i, r in enumerate(rows) if r["worlds"] == n and r["path"] == "warp_fused"
                                    and r["precision"] == "fp32"), -1))
        for i, o in outputs.items():
            if o is not None and ref_out is not None:
                rows[i]["max_rel_diff_vs_fused_fp32"] = float(np.abs(o - ref_out).max() / np.abs(ref_out).max())
        fl = flops_per_world(folded) * n
        for r in rows:
            if r["worlds"] == n:
                r["tflops"] = fl / (r["ms"] * 1e-3) / 1e12 if r["path"] != "warp_baked" else None
                if peak and r["tflops"]:
                    r["fraction_of_peak"] = r["tflops"] * 1e12 / peak[r["precision"]]
                r["ns_per_world"] = r["ms"] * 1e6 / n
    print(f"{'path':11s} {'prec':5s} {'tile':>15s} {'worlds':>8s} {'ms':>9s} {'ns/world':>9s} {'TFLOP/s':>8s} "
          f"{'of peak':>8s} {'rel diff':>9s}")
    for r in rows:
        tf = f"{r['tflops']:8.2f}" if r.get("tflops") else "       -"
        fr = f"{100 * r['fraction_of_peak']:7.1f}%" if r.get("fraction_of_peak") else "       -"
        rd = f"{r['max_rel_diff_vs_fused_fp32']:9.1e}" if "max_rel_diff_vs_fused_fp32" in r else "        -"
        tile = ",".join(map(str, r["tile"])) if "tile" in r else "-"
        print(f"{r['path']:11s} {r['precision']:5s} {tile:>15s} {r['worlds']:8d} {r['ms']:9.3f} {r['ns_per_world']:9.1f} "
              f"{tf} {fr} {rd}")
    path = save("bench_sdm", {"env": environment(args.device), "settings": vars(args), "results": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
