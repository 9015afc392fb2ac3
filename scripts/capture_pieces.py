"""Capture each piece of a PPO iteration in a CUDA graph on its own and say which fail (CUDA only).

    python scripts/capture_pieces.py     (on a GPU machine; about a minute with a warm kernel cache)

Trains the box model for three iterations (eager) and, after the second, captures on a side stream:
the policy's act, env.step, get_observations, process_env_step, compute_returns, the actor and
critic forward, forward + backward, the gradient clip, the optimizer step, the normalizer update,
the adaptive learning rate and the whole update body; each is replayed once. A piece that fails
prints the torch operator that raised and where it was called from, so that a capture failure of
the whole iteration ("operation failed due to a previous error during capture") can be traced to
its operation. Its output on an H100, 2026-12-22: benchmarks/results/capture_pieces-*.log.
"""
import traceback, warnings
import torch, warp as wp
from torch.utils._python_dispatch import TorchDispatchMode

wp.init()
from corl_warp.train.graphs import recover_generator  # noqa: E402
from corl_warp.train.config import PoseEnvConfig, PPOConfig, TrainConfig  # noqa: E402
from corl_warp.train.runner import train  # noqa: E402

DEV = "cuda:0"


class Raised(TorchDispatchMode):
    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        try:
            return func(*args, **(kwargs or {}))
        except Exception as e:
            print(f"    RAISED in torch {func}: {str(e).splitlines()[0][:160]}")
            print("    " + "    ".join(traceback.format_stack(limit=9)[:-1]))
            raise


def cap(name, fn, warp_too=True, grad=False):
    s = torch.cuda.Stream(device=DEV)
    s.wait_stream(torch.cuda.current_stream())
    torch.cuda.synchronize()
    g = torch.cuda.CUDAGraph()
    ws = wp.stream_from_torch(s)
    ok = True
    try:
        ctx = torch.inference_mode(not grad)
        with ctx, torch.cuda.graph(g, stream=s, capture_error_mode="thread_local"):
            if warp_too:
                wp.capture_begin(device=DEV, stream=ws, external=True)
            try:
                with Raised():
                    fn()
            finally:
                if warp_too:
                    wp.capture_end(device=DEV, stream=ws)
    except Exception as e:  # noqa: BLE001
        ok = False
        print(f"  {name}: FAILED ({type(e).__name__}: {str(e).splitlines()[0][:160]})")
        recover_generator(DEV)
    if ok:
        try:
            g.replay(); torch.cuda.synchronize()
            print(f"  {name}: captured and replayed OK")
        except Exception as e:  # noqa: BLE001
            print(f"  {name}: captured, REPLAY FAILED {e}")
    torch.cuda.synchronize()


def pieces(runner, rec):
    if rec.get("it") != 1:
        return
    alg, env = runner.alg, runner.env
    print("=== pieces at iteration 1", flush=True)
    obs = env.get_observations()
    with torch.inference_mode():
        actions = alg.act(obs).clone()
        alg.transition.clear()
    cap("act", lambda: alg.act(obs), warp_too=False)
    with torch.inference_mode():
        alg.transition.clear()
    a_static = actions.clone()
    cap("env.step", lambda: env.step(a_static))
    cap("env.get_observations", lambda: env.get_observations(), warp_too=False)
    # process_env_step needs a transition: act eagerly, step eagerly, capture the storage write
    with torch.inference_mode():
        alg.storage.clear()
        o = env.get_observations(); alg.act(o)
        o2, r, d, ex = env.step(alg.transition.actions)
    cap("process_env_step", lambda: alg.process_env_step(o2, r, d, ex), warp_too=False)
    with torch.inference_mode():
        alg.storage.clear(); alg.transition.clear()
        for _ in range(alg.storage.num_transitions_per_env):  # a real rollout, eagerly
            act = alg.act(o); o, r, d, ex = env.step(act); alg.process_env_step(o, r, d, ex)
    cap("compute_returns", lambda: alg.compute_returns(o), warp_too=False)
    with torch.inference_mode():
        alg.compute_returns(o)
    alg._draw_order()
    if alg._lr_opt is None:
        alg._capturable_optimizer()
    b = next(alg._mini_batches())

    def fwd():
        alg.actor(b.observations, stochastic_output=True)
        alg.actor.get_output_log_prob(b.actions)
        alg.critic(b.observations)
    cap("actor+critic forward (grad)", fwd, warp_too=False, grad=True)

    def fwd_bwd():
        alg.actor(b.observations, stochastic_output=True)
        lp = alg.actor.get_output_log_prob(b.actions)
        v = alg.critic(b.observations)
        loss = lp.mean() + v.pow(2).mean() + alg.actor.output_entropy.mean()
        alg.optimizer.zero_grad(); loss.backward()
    for _ in range(2):  # warm-ups on a side stream, as CudaGraphCallable does
        s = torch.cuda.Stream(device=DEV); s.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(s):
            fwd_bwd()
        torch.cuda.current_stream().wait_stream(s)
    cap("forward+backward", fwd_bwd, warp_too=False, grad=True)
    cap("clip_grad_norm", lambda: torch.nn.utils.clip_grad_norm_(alg.actor.parameters(), 1.0), warp_too=False, grad=True)
    cap("optimizer.step", lambda: alg.optimizer.step(), warp_too=False, grad=True)
    obs_flat = alg.storage.observations.flatten(0, 1)
    cap("update_normalization", lambda: (alg.actor.update_normalization(obs_flat), alg.critic.update_normalization(obs_flat)),
        warp_too=False, grad=True)
    kl = torch.tensor(0.01, device=DEV)
    cap("adapt_learning_rate", lambda: alg._adapt_learning_rate(kl), warp_too=False, grad=True)
    for _ in range(2):
        s = torch.cuda.Stream(device=DEV); s.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(s):
            alg._run_updates()
        torch.cuda.current_stream().wait_stream(s)
    cap("whole _run_updates", alg._run_updates, warp_too=False, grad=True)
    alg.storage.clear()
    print("=== pieces done", flush=True)


warnings.simplefilter("always")
cfg = TrainConfig(drag="box", iterations=3, out="/tmp/diag2", device=DEV, export=False,
                  env=PoseEnvConfig(num_envs=2048, seed=2), ppo=PPOConfig(cuda_graph=False))
train(cfg, print_fn=lambda *a, **k: None, on_iteration=pieces)
