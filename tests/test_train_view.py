"""`corl-warp train --view`: training streams a few worlds to a live viewer, then frees its port."""

import socket

import corl_warp.viewer as viewer_pkg
from corl_warp import model_from_effects
from corl_warp.train.config import PoseEnvConfig, PPOConfig, TrainConfig, ViewConfig
from corl_warp.train.runner import train


def test_training_streams_worlds_to_the_viewer(tmp_path, monkeypatch):
    calls = []
    real = viewer_pkg.stream_worlds

    def spy(viewer, sim, worlds, goals=None, **kw):
        calls.append((list(worlds), sim.num_worlds))
        spy.viewer = viewer
        return real(viewer, sim, worlds=worlds, goals=goals, **kw)

    monkeypatch.setattr(viewer_pkg, "stream_worlds", spy)
    cfg = TrainConfig(env=PoseEnvConfig(num_envs=16), iterations=2, ppo=PPOConfig(num_steps_per_env=8),
                      out=str(tmp_path / "run"), device="cpu", export=False,
                      view=ViewConfig(enabled=True, port=0, worlds=3, every=2))
    result = train(cfg, model=model_from_effects(["buoyancy", "inertia_box"]), print_fn=lambda *a, **k: None)
    assert len(result.history) == 2
    assert len(calls) >= 2 * 8 // 2 - 1 and all(w == [0, 1, 2] and n == 16 for w, n in calls)
    port = spy.viewer.port
    with socket.socket() as s:  # closed after training: the port can be bound again
        s.bind(("127.0.0.1", port))
