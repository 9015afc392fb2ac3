"""A TorchScript stand-in for a trained policy: :class:`corl_warp.missions.PDController` in torch.

For demos and tests before a trained policy exists::

    python -c "from corl_warp.viewer.pd_policy import export_pd_policy; export_pd_policy('pd.pt')"
    corl-warp view --policy pd.pt --pattern field

Same observation (17 floats) and action (one command in [-1, 1] per thruster of the vehicle) as a
trained policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["pd_policy_module", "export_pd_policy"]


def pd_policy_module(vehicle=None, **gains):
    """A ``torch.nn.Module`` computing ``PDController(vehicle, **gains)`` (scriptable)."""
    import torch

    from ..missions import PDController
    from ..assets import REFERENCE_VEHICLE
    from ..vehicle import load_vehicle

    if vehicle is None:
        vehicle = load_vehicle(REFERENCE_VEHICLE)
    pd = PDController(vehicle, **gains)

    def buf(a):
        return torch.as_tensor(np.asarray(a, dtype=np.float32))

    class PDPolicy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("pinv_t", buf(pd.pinv.T))
            self.register_buffer("kp", buf(pd.kp))
            self.register_buffer("kd", buf(pd.kd))
            self.register_buffer("max_fwd", buf(vehicle.thruster_max_fwd))
            self.register_buffer("max_rev", buf(vehicle.thruster_max_rev))
            self.register_buffer("inv_exp", buf(1.0 / vehicle.thruster_exponent))
            self.register_buffer("dead_band", buf(vehicle.thruster_dead_band))
            self.max_force = float(pd.max_force)
            self.max_torque = float(pd.max_torque)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            qt, q, v, w, off = obs[:, 0:4], obs[:, 4:8], obs[:, 8:11], obs[:, 11:14], obs[:, 14:17]
            ax, ay, az, aw = -q[:, 0], -q[:, 1], -q[:, 2], q[:, 3]
            bx, by, bz, bw = qt[:, 0], qt[:, 1], qt[:, 2], qt[:, 3]
            ex = aw * bx + ax * bw + ay * bz - az * by
            ey = aw * by - ax * bz + ay * bw + az * bx
            ez = aw * bz + ax * by - ay * bx + az * bw
            ew = aw * bw - ax * bx - ay * by - az * bz
            rot = 2.0 * torch.sign(ew + 1e-12).unsqueeze(1) * torch.stack([ex, ey, ez], dim=1)
            f = self.kp[:3] * off - self.kd[:3] * v
            m = self.kp[3:] * rot - self.kd[3:] * w
            f = f * torch.clamp(self.max_force / torch.clamp(torch.linalg.vector_norm(f, dim=1, keepdim=True), min=1e-9), max=1.0)
            m = m * torch.clamp(self.max_torque / torch.clamp(torch.linalg.vector_norm(m, dim=1, keepdim=True), min=1e-9), max=1.0)
            thrust = torch.cat([f, m], dim=1) @ self.pinv_t
            mx = torch.where(thrust >= 0, self.max_fwd, self.max_rev)
            s = torch.clamp(thrust.abs() / mx, 0.0, 1.0) ** self.inv_exp
            a = torch.where(s > 0, self.dead_band + (1 - self.dead_band) * s, torch.zeros_like(s))
            return torch.sign(thrust) * a

    return PDPolicy()


def export_pd_policy(path: str | Path, vehicle=None, **gains) -> Path:
    """Save the PD stand-in as a TorchScript file loadable by ``corl-warp view --policy``."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.jit.script(pd_policy_module(vehicle, **gains)).save(str(path))
    return path
