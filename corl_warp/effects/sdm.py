"""``sdm``: the surrogate drag model inside the simulator step.

The SDM (paper: two MLPs, 3 -> 1024 -> 1024 -> 6, on (u, v, w) and (p, q, r), outputs summed)
is evaluated on the velocity relative to the water, nu_r, and its wrench added to ``body_f``.
Three evaluation paths, one result:

- ``mlp`` (CUDA default): one fused Warp tile kernel evaluates both MLPs for a tile of TB worlds
  and sums them (:mod:`corl_warp.effects.sdm_mlp`; its tiling is the effect's :attr:`SDM.launch`).
  ``precision = "tf32"`` uses TF32 tensor-core products with fp32 accumulation, ``"bf16"``
  bfloat16 layer-2 weights and activations with fp32 accumulation.
- ``torch`` (CPU default): the same network through torch on zero-copy views of the input and
  output buffers (faster than Warp's scalar CPU GEMM; docs/performance.md). Not capturable in a
  CUDA graph.
- ``baked``: each MLP tabulated once on a G^3 grid over its training range and interpolated
  trilinearly (:mod:`corl_warp.effects.sdm_baked`); the grid is cached next to the weights file.

Velocities outside the training range are counted per net (:meth:`SDM.out_of_range`): the
SDM extrapolates, and users must know.
"""

from __future__ import annotations

import warp as wp

from ..errors import InputError
from .base import Effect, Param, register
from .frames import add_body_wrench, relative_twist
from .sdm_baked import baked_grids, count_out_of_range, eval_sdm_baked
from .sdm_mlp import PRECISIONS, SDMLaunch, eval_sdm_mlp, make_mlp_tile_kernel, stacked_weights
from .sdm_torch import torch_layers, torch_mlp

__all__ = ["SDM", "SDMLaunch", "eval_sdm_inputs", "eval_sdm_outputs", "baked_for_training", "with_sdm_mode"]


@wp.kernel
def sdm_inputs_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Training range of the linear and the angular net:
    lin_lo: wp.vec3,
    lin_hi: wp.vec3,
    ang_lo: wp.vec3,
    ang_hi: wp.vec3,
    # Out:
    x: wp.array2d[float],  # (P, 6) nu_r, P >= N padded with zeros
    out_of_range: wp.array[int],  # (2,) worlds outside the lin / ang training range (accumulated)
):
    i = wp.tid()
    v, w = relative_twist(body_q[i], body_qd[i], current[i % current.shape[0]])
    for k in range(3):
        x[i, k] = v[k]
        x[i, 3 + k] = w[k]
    count_out_of_range(v, w, lin_lo, lin_hi, ang_lo, ang_hi, out_of_range)


@wp.kernel
def sdm_outputs_kernel(
    body_q: wp.array[wp.transform],
    y: wp.array2d[float],  # (P, 6) body-frame wrench
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    add_body_wrench(body_f, i, body_q[i], wp.vec3(y[i, 0], y[i, 1], y[i, 2]), wp.vec3(y[i, 3], y[i, 4], y[i, 5]))


def eval_sdm_inputs(state, params, ranges: tuple, x: wp.array, out_of_range: wp.array) -> None:
    """Write nu_r (velocity relative to ``params.current``, body frame) of each world into the
    rows of ``x`` (P, 6); count evaluations outside ``ranges`` = (lin lo, lin hi, ang lo, ang hi)."""
    wp.launch(sdm_inputs_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, params.current, *ranges],
              outputs=[x, out_of_range], device=x.device)


def eval_sdm_outputs(state, y: wp.array, body_f: wp.array) -> None:
    """Add the body-frame wrenches in the rows of ``y`` (P, 6) to ``body_f``."""
    wp.launch(sdm_outputs_kernel, dim=len(state.body_q), inputs=[state.body_q, y], outputs=[body_f],
              device=body_f.device)


@register
class SDM(Effect):
    """Surrogate drag model: sum of the linear-velocity MLP and the angular-velocity MLP outputs.

    ``launch`` (an :class:`SDMLaunch`, None: :meth:`SDMLaunch.default` of the device) tiles the
    fused kernel of mode ``mlp``; change it with :meth:`set_launch`.
    """

    name = "sdm"
    role = "hydrodynamic"
    params = (
        Param("weights", (), "-", "SDM weights file (corl-warp sdm train)", kind="path"),
        Param("mode", (), "-", "evaluation path", kind="choice", choices=("auto", "mlp", "torch", "baked")),
        Param("precision", (), "-", "precision of the fused MLP's layer-2 products (fp32 accumulation)", kind="choice",
              choices=PRECISIONS),
        Param("grid", (), "-", "points per axis of the baked grid", lo=4, hi=512, integer=True),
    )

    def defaults(self, vehicle):
        return {"mode": "auto", "precision": "fp32", "grid": 64.0}

    def __init__(self, vehicle, values=None, where="", launch: SDMLaunch | None = None):
        super().__init__(vehicle, values, where)
        self.launch = launch
        if "weights" not in self.values:
            raise InputError(f"{self.where}: parameter 'weights' (path of the SDM file) is required")
        from ..assets import resolve_asset
        from ..sdm.file import vehicle_identity
        from ..sdm.weights import load_folded

        path = resolve_asset(self.values["weights"])
        self.folded, self.torch_model = load_folded(path, expect_vehicle=vehicle_identity(vehicle))

    def set_launch(self, launch: SDMLaunch | None) -> None:
        """Tile the fused kernel with ``launch`` (None: the device default); rebinds if bound."""
        self.launch = launch
        self.rebind()

    def resolved_mode(self, device) -> str:
        mode = self.values["mode"]
        if mode == "auto":
            return "mlp" if device.is_cuda else "torch"
        return mode

    def bind(self, sim):
        super().bind(sim)
        dev = sim.device
        self.mode = self.resolved_mode(dev)
        self._count = wp.zeros(2, dtype=int, device=dev)
        f = self.folded
        if self.mode == "baked":
            g = int(self.values["grid"][0])
            lin, ang = baked_grids(f, g)
            self._baked = (wp.array(lin, dtype=float, device=dev), wp.array(ang, dtype=float, device=dev), g,
                           wp.vec3(*f.lin.lo), wp.vec3(*f.lin.hi), wp.vec3(*f.ang.lo), wp.vec3(*f.ang.hi))
            return
        launch = self.bound_launch = self.launch or SDMLaunch.default(dev)
        tb = launch.tile[0]
        padded = (sim.num_worlds + tb - 1) // tb * tb
        self._x = wp.zeros((padded, 6), dtype=float, device=dev)
        self._y = wp.zeros((padded, 6), dtype=float, device=dev)
        self._ranges = (wp.vec3(*f.lin.lo), wp.vec3(*f.lin.hi), wp.vec3(*f.ang.lo), wp.vec3(*f.ang.hi))
        if self.mode == "mlp":
            if len(f.lin.weights_t) != 3 or f.lin.hidden != f.ang.hidden:
                raise InputError(f"{self.where}: the fused kernel needs two hidden layers of the same widths in both "
                                 f"nets (got {f.lin.hidden} and {f.ang.hidden}); use mode = \"torch\"")
            h1, h2 = f.lin.hidden
            tk, tn = min(launch.tile[1], h1), min(launch.tile[2], h2)
            prec = self.values["precision"]
            self._kernel = make_mlp_tile_kernel(h1, h2, tb, tk, tn, prec, launch.hold_layer1)
            self._loops = (2, h2 // tn, h1 // tk)
            self._weights = stacked_weights(f, prec, dev)
        else:
            if sim.use_graph:
                raise InputError(f"{self.where}: mode 'torch' cannot run inside a CUDA graph; use mode 'mlp' or 'baked' "
                                 "or Simulator(use_graph=False)")
            tdev = wp.device_to_torch(dev)
            self._tx = wp.to_torch(self._x)
            self._ty = wp.to_torch(self._y)
            self._tnets = [torch_layers(net, tdev) for net in (f.lin, f.ang)]

    def _torch_forward(self) -> None:
        import torch

        with torch.inference_mode():
            lin, ang = (torch_mlp(layers, self._tx[:, 3 * n:3 * n + 3]) for n, layers in enumerate(self._tnets))
            self._ty.copy_(lin + ang)

    def apply(self, model, state, params):
        if self.mode == "baked":
            eval_sdm_baked(state, params, self._baked, self._count, state.body_f)
            return
        eval_sdm_inputs(state, params, self._ranges, self._x, self._count)
        if self.mode == "mlp":
            eval_sdm_mlp(self._kernel, self._x, self._weights, self._loops, self.bound_launch, self._y)
        else:
            self._torch_forward()
        eval_sdm_outputs(state, self._y, state.body_f)

    def out_of_range(self) -> dict:
        """World-evaluations outside the training range so far, per net, since binding."""
        c = self._count.numpy()
        return {"linear": int(c[0]), "angular": int(c[1])}


def baked_for_training(model):
    """``model`` with an ``sdm`` effect of mode ``auto`` switched to its ``baked`` grid (the same SDM, each MLP
    tabulated on its grid and interpolated: 0.3% of the SDM's own error against its data at 64^3, ~200x
    faster than the MLP on the CPU and 85-270x on a GPU), on every device, and the grid size when it was
    switched; an explicit mode (``mlp``, ``torch``, ``baked``) is kept, as is a model without an SDM (grid None)."""
    sdm = model.effect("sdm")
    if sdm is None or sdm.values.get("mode", "auto") != "auto":
        return model, None
    return with_sdm_mode(model, "baked"), int(sdm.to_toml_values().get("grid", 64))


def with_sdm_mode(model, mode: str):
    """A copy of ``model`` with its ``sdm`` effect evaluated in ``mode`` (auto, mlp, torch, baked), its other
    parameters (weights, grid, precision) kept."""
    return model.with_effect("sdm", **dict(model.effect("sdm").to_toml_values(), mode=mode))
