"""What a CUDA graph cannot record, looked for on the CPU in the code the trainer captures on CUDA.

A capture fails at the first operation that needs the host: a tensor read back (``.item()``,
``float(t)``, ``bool(t)``, ``nonzero``, boolean-mask indexing), a ``randperm`` (CUDA computes one of
fewer than 30,000 elements on the host), ``torch.normal`` with a tensor std (its CUDA kernel checks
``std >= 0`` on the host), a Warp array copied to or from numpy, a synchronisation. H100 runs found
the randperm and the normal only after the captures had failed; these tests find such operations on
the CPU: the captured update's body (:meth:`PosePPO._run_updates`, with the capturable optimizer the
captured configuration uses) and the captured rollout's (:meth:`Rollout._collect` on the pose env)
run under torch's dispatch tracer and with Warp's host copies recorded, and must do none of them.
"""

from __future__ import annotations

import contextlib
import traceback

import pytest
import torch
import warp as wp
from torch.utils._python_dispatch import TorchDispatchMode

from corl_warp import assets
from corl_warp.model import load_model
from corl_warp.train.collect import Rollout
from corl_warp.train.config import PoseEnvConfig
from corl_warp.train.env import AUVPoseEnv

from test_train_rsl_rl import STEPS, StubEnv, _manual_rollout, build_alg

# the aten operators that read a tensor back to the host or compute on it (overload names stripped)
HOST_OPS = {"_local_scalar_dense", "item", "is_nonzero", "nonzero", "nonzero_static", "equal", "allclose",
            "masked_select", "_unique2", "unique_dim", "unique_consecutive", "randperm", "repeat_interleave",
            "_assert_async", "_assert_scalar", "multinomial", "bincount", "histc"}
# overloads whose CUDA kernel checks a tensor argument on the host: normal with a tensor std (std >= 0)
HOST_OVERLOADS = {"aten.normal.Tensor_Tensor", "aten.normal.float_Tensor", "aten.normal.Tensor_Tensor_out",
                  "aten.normal.float_Tensor_out"}


class HostAudit(TorchDispatchMode):
    """Records torch operators of HOST_OPS, and Warp's host copies and synchronisations, with where they
    were called from."""

    def __init__(self):
        super().__init__()
        self.found: list[str] = []
        self._patches = contextlib.ExitStack()

    def _record(self, what: str) -> None:
        here = [f for f in traceback.extract_stack()[:-2] if "torch/utils/_python_dispatch" not in f.filename]
        self.found.append(f"{what} at " + " <- ".join(f"{f.filename.rsplit('/', 2)[-1]}:{f.lineno}"
                                                      for f in here[-1:-4:-1]))

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.__name__.split(".")[0]
        if name in HOST_OPS or str(func) in HOST_OVERLOADS:
            self._record(f"torch {func}")
        elif name in ("index", "index_put", "index_put_") and any(  # a boolean mask: a nonzero inside
                isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in (args[1] or ())):
            self._record(f"torch {func} with a boolean mask")
        return func(*args, **(kwargs or {}))

    def __enter__(self):
        def spy(owner, name, when=lambda *a, **k: True):
            original = getattr(owner, name)

            def wrapped(*a, **k):
                if when(*a, **k):
                    self._record(f"warp {name}")
                return original(*a, **k)

            self._patches.enter_context(pytest.MonkeyPatch.context()).setattr(owner, name, wrapped)

        for name in ("numpy", "list"):
            spy(wp.array, name)
        spy(wp.array, "assign", lambda arr, src, *a, **k: not isinstance(src, wp.array))
        for name in ("synchronize", "synchronize_device", "synchronize_stream"):
            spy(wp, name)
        return super().__enter__()

    def __exit__(self, *exc):
        self._patches.close()
        return super().__exit__(*exc)


def test_the_audit_finds_host_reads():
    """The audit's own check: it sees an ``.item()``, a mask index, a randperm, a Warp numpy copy and a
    tensor-std normal."""
    x = torch.arange(6.0)
    with HostAudit() as audit:
        float(x.sum())
        _ = x[x > 2]
        torch.randperm(5)
        wp.zeros(3, device="cpu").numpy()
        torch.normal(x, x + 1.0)
    kinds = " ".join(audit.found)
    for op in ("_local_scalar_dense", "boolean mask", "randperm", "warp numpy", "normal.Tensor_Tensor"):
        assert op in kinds, (op, audit.found)


def test_captured_update_reads_nothing_back():
    """The update's body in its captured configuration (fused Adam, capturable, learning rate on the
    device) reads nothing back; rsl-rl's eager configuration does (its float learning rate), which the
    audit sees."""
    alg = build_alg("corl_warp.train.ppo:PosePPO", fused=True)
    alg._capturable_optimizer()  # what cuda_graph=True sets up (it refuses the CPU)
    torch.manual_seed(2)
    _manual_rollout(alg, StubEnv(seed=1))
    alg._draw_order()  # drawn outside the capture
    for _ in range(2):  # the first call creates the optimizer's state; both are what the graph records
        with HostAudit() as audit:
            alg._run_updates()
        assert audit.found == [], "\n".join(audit.found)
    eager = build_alg("corl_warp.train.ppo:PosePPO", fused=True)
    _manual_rollout(eager, StubEnv(seed=1))
    eager._draw_order()
    with HostAudit() as audit:
        eager._run_updates()
    assert any("_local_scalar_dense" in f or "item" in f for f in audit.found)


@pytest.mark.parametrize("model_file,baked", [("BOX_MODEL", False), ("SDM_MODEL", False), ("SDM_MODEL", True)],
                         ids=["box", "sdm", "sdm-baked"])
def test_captured_rollout_reads_nothing_back(model_file, baked):
    """A whole rollout of the pose env (actions, Warp physics, resets on the device, storage writes,
    returns) reads nothing back to the host: with the inertia box, the SDM evaluated by torch (its
    CPU default) and the baked SDM (what training uses)."""
    from corl_warp.effects.sdm import baked_for_training

    model = load_model(getattr(assets, model_file))
    if baked:
        model, grid = baked_for_training(model)
        assert grid == 64
    env = AUVPoseEnv(model, PoseEnvConfig(num_envs=64, seed=1), device="cpu")
    alg = build_alg("corl_warp.train.ppo:PosePPO", fused=True)
    rollout = Rollout(alg, env, STEPS)
    env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
    rollout.run()  # the first, eager, rollout (lazy allocations), as the warm-up does on CUDA
    alg.update()
    with torch.inference_mode(), HostAudit() as audit:
        rollout._collect()
    assert audit.found == [], "\n".join(audit.found)
    assert alg.storage.step == STEPS and torch.isfinite(alg.storage.returns).all()


def test_capturable_gaussian_samples_rsl_rls_numbers():
    """The actor's distribution draws what rsl-rl's GaussianDistribution draws, bit for bit, on the same
    generator state (its log-probabilities, entropy and KL are rsl-rl's own code)."""
    from rsl_rl.modules.distribution import GaussianDistribution

    from corl_warp.train.distribution import CapturableGaussian

    for n in (1, 37, 4096):
        ref, ours = GaussianDistribution(6, init_std=0.7), CapturableGaussian(6, init_std=0.7)
        with torch.no_grad():
            ref.std_param.copy_(torch.linspace(0.2, 1.5, 6))
            ours.std_param.copy_(ref.std_param)
        mean = torch.randn(n, 6, generator=torch.Generator().manual_seed(n))
        ref.update(mean)
        ours.update(mean)
        torch.manual_seed(11)
        a = ref.sample()
        torch.manual_seed(11)
        with HostAudit() as audit:
            b = ours.sample()
        assert torch.equal(a, b) and audit.found == []
        assert torch.equal(ours.log_prob(b), ref.log_prob(a))
    big = CapturableGaussian(1, init_std=2.0)
    big.update(torch.full((200_000, 1), 3.0))
    x = big.sample()
    assert float(x.mean()) == pytest.approx(3.0, abs=0.02) and float(x.std()) == pytest.approx(2.0, abs=0.02)


def test_captured_update_is_refused_where_it_cannot_run():
    """cuda_graph: None is off on the CPU (the same code runs eagerly); asking for it on the CPU is refused
    with what it needs."""
    from corl_warp.errors import InputError

    assert build_alg("corl_warp.train.ppo:PosePPO").cuda_graph is False
    with pytest.raises(InputError, match="cuda_graph needs a CUDA device"):
        build_alg("corl_warp.train.ppo:PosePPO", cuda_graph=True)
