"""The browser viewer, headless on localhost: page served, scene messages arrive, clean stop.

Each test starts a viewer on a free loopback port, fetches the page over HTTP, connects a
websocket client speaking viser's protocol, decodes the scene messages (zstd-compressed
msgpack) and looks for the node names the viewer logs, then stops it and checks the port
is closed.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("viser")
websockets_sync = pytest.importorskip("websockets.sync.client")

STARTUP_TIMEOUT = 60.0  # [s] imports + Warp init on a loaded 2-core machine
MESSAGE_TIMEOUT = 20.0  # [s] to see every expected scene node


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _strings(obj, out: set):
    if isinstance(obj, str):
        out.add(obj)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _strings(k, out)
            _strings(v, out)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _strings(v, out)


def decode(raw: bytes) -> list[dict]:
    """One websocket frame of viser's wire format -> its messages."""
    import msgspec
    import zstandard

    n_inner = int.from_bytes(raw[0:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
    return msgspec.msgpack.decode(inner)["messages"]


def collect_names(port: int, wanted: list[str], timeout: float = MESSAGE_TIMEOUT) -> tuple[set, set]:
    """Connect as a client; return (message types seen, strings seen) once every ``wanted``
    prefix is among the strings (or the timeout passes)."""
    import viser

    types, strings = set(), set()
    with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                 max_size=None, open_timeout=10) as ws:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                raw = ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(raw, str):
                continue
            for m in decode(raw):
                types.add(m.get("type"))
                _strings(m, strings)
            if all(any(s.startswith(w) for s in strings) for w in wanted):
                break
    return types, strings


def assert_has(strings: set, wanted: list[str]):
    missing = [w for w in wanted if not any(s.startswith(w) for s in strings)]
    assert not missing, f"scene nodes not seen: {missing}; saw e.g. {sorted(s for s in strings if s.startswith('/'))[:40]}"


def http_ok(port: int):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
        body = r.read()
        assert r.status == 200
    assert b"<title>Viser</title>" in body or b"viser" in body.lower()


@pytest.fixture
def log_csv(tmp_path):
    """A 20 s, 50 Hz log along the first leg of the field pattern."""
    t = np.arange(0, 20, 0.02)
    x = -2.0 + 0.2 * t
    df = pd.DataFrame({"t": t, "x": x, "y": 2.0, "z": -2.0, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0,
                       "u": 0.2, "v": 0.0, "w": 0.0, "p": 0.0, "q": 0.0, "r": 0.0,
                       **{f"cmd{i}": (0.3 if i < 2 else 0.0) for i in range(6)}})
    path = tmp_path / "leg.csv"
    df.to_csv(path, index=False)
    return path


def test_replay_cli_serves_scene_and_vehicle(log_csv, tmp_path):
    port = free_port()
    code = ("import sys; from corl_warp.cli import main; "
            f"sys.exit(main(['view', '--log', {str(log_csv)!r}, '--log', {str(log_csv)!r}, '--pattern', 'field', "
            f"'--port', '{port}', '--duration', '120']))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + STARTUP_TIMEOUT
        while not any("corl-warp viewer: http://127.0.0.1:" in ln for ln in lines):
            assert proc.poll() is None, "viewer exited early:\n" + "".join(lines)
            assert time.monotonic() < end, "viewer did not print its URL:\n" + "".join(lines)
            time.sleep(0.2)
        assert any(f":{port}/" in ln for ln in lines)
        http_ok(port)
        wanted = ["/scene/seafloor", "/scene/coral_", "/scene/tag_", "/model/shapes", "/goals/wp_0", "/path",
                  "/trail/0", "/trail/1", "/track/", "/thrust/0"]
        types, strings = collect_names(port, wanted)
        assert_has(strings, wanted)
        assert any("Mesh" in str(t) for t in types)
        proc.send_signal(signal.SIGTERM)  # the CLI maps it to a clean stop
        assert proc.wait(timeout=30) == 0, "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)
    out = "".join(lines)
    assert ("replayed" in out and "frames" in out) or "viewer stopped" in out, out
    assert not port_open(port), "port still open after the viewer stopped"


def test_policy_mode_and_stream_worlds_in_process(tmp_path):
    import warp as wp

    from corl_warp import Simulator, model_from_effects
    from corl_warp.missions import make_pattern
    from corl_warp.scenes.reef import read_scene
    from corl_warp.viewer import VehicleViewer, export_pd_policy, policy_controller, stream_worlds
    from corl_warp.viewer.live import LiveApp

    wp.config.quiet = True
    policy = policy_controller(export_pd_policy(tmp_path / "pd.pt"))
    model = model_from_effects(["buoyancy", "inertia_box"])
    sim = Simulator(model, 1, device="cpu")
    scene = read_scene("tank")
    pattern = make_pattern("tank", origin=scene.pattern_origin, heading=scene.pattern_heading)
    viewer = VehicleViewer(port=0, verbose=False)
    port = viewer.port
    app = LiveApp(viewer, sim, scene, pattern, controller=policy)
    result = {}
    runner = threading.Thread(target=lambda: result.update(app.run(duration=30.0, speed=4.0)), daemon=True)
    runner.start()
    try:
        http_ok(port)
        wanted = ["/scene/tank", "/scene/tag_0", "/model/shapes", "/goals/wp_3", "/path", "/trail/0", "/thrust/0"]
        _, strings = collect_names(port, wanted)
        assert_has(strings, wanted)
        assert "inertia_box" in strings  # the panel's drag model
        end = time.monotonic() + 30.0
        while app.mission.index < 1 and runner.is_alive() and time.monotonic() < end:
            time.sleep(0.2)  # the PD stand-in reaches the first corner in ~4 s of simulated time
    finally:
        viewer.close()  # is_running() turns False: the run loop ends
        runner.join(timeout=30)
    assert not runner.is_alive()
    assert result["steps"] > 0 and app.mission.index >= 1, result
    first = app.mission.result.segments[0]
    assert first.reached and first.traversal_time > 0
    assert not port_open(port)

    # the training hook: a few worlds of a multi-world simulator
    sim4 = Simulator(model, 4, device="cpu")
    states = np.tile(pattern.start_state(), (4, 1))
    states[:, 0] += np.arange(4)
    sim4.set_states(states)
    sim4.set_commands(np.full(6, 0.3))
    viewer = VehicleViewer(port=0, verbose=False)
    port = viewer.port
    try:
        for _ in range(3):
            sim4.step(5)
            stream_worlds(viewer, sim4, worlds=[1, 3], goals=np.zeros((4, 3)))
        wanted = ["/model/shapes", "/trail/world_1", "/trail/world_3", "/goals/stream", "/thrust/stream"]
        _, strings = collect_names(port, wanted)
        assert_has(strings, wanted)
        assert not any(s.startswith("/trail/world_0") for s in strings)
    finally:
        viewer.close()
    assert not port_open(port)


# -- scenes ---------------------------------------------------------------------------------

def test_scene_assets_geometry_and_determinism():
    from corl_warp.missions import field_u, tank_box
    from corl_warp.scenes.reef import heightfield, load_scene, read_scene, reef_meshes, scene_path

    for name in ("reef", "tank"):
        assert scene_path(name).stat().st_size < 3e6
    reef = read_scene("reef")
    roles = [m.role for m in reef.meshes]
    assert roles.count("seafloor") == 1 and roles.count("coral") >= 10 and roles.count("rock") >= 5
    assert roles.count("marker") == 4
    floor = reef.mesh("seafloor")
    lo, hi = floor.vertices.min(axis=0), floor.vertices.max(axis=0)
    assert np.allclose(hi[:2] - lo[:2], 20.0) and 0.3 < hi[2] - lo[2] < 1.5  # 20 x 20 m, with relief
    # the field pattern flies above everything, and a marker lies under each U corner
    pat = field_u(origin=reef.pattern_origin, heading=reef.pattern_heading)
    top = max(m.vertices[:, 2].max() for m in reef.meshes)
    assert pat.path()[:, 2].min() > top + 0.5
    tags = np.array([m.vertices.mean(axis=0)[:2] for m in reef.role("marker")])
    assert np.allclose(np.sort(tags, axis=0), np.sort(pat.path()[:, :2], axis=0), atol=1e-3)
    # deterministic by seed; the committed USD is what the generator writes (to its rounding)
    again = reef_meshes(seed=0).meshes[0]
    assert np.allclose(again.vertices, floor.vertices, atol=1e-3)
    assert not np.allclose(heightfield(seed=1)[2], heightfield(seed=0)[2])
    # black and white cells on the markers
    tag = reef.role("marker")[0]
    assert tag.colors.min() < 0.1 and tag.colors.max() > 0.9

    tank = read_scene("tank")
    box = tank_box(origin=tank.pattern_origin, heading=tank.pattern_heading)
    walls = tank.mesh("tank").vertices
    assert np.all(np.abs(box.path()[:, :2]) < np.abs(walls[:, :2]).max())  # the box fits inside
    assert np.allclose(np.abs(box.path()[:4, :2]), 0.85)
    floor_tags = [m for m in tank.role("marker") if np.ptp(m.vertices[:, 2]) < 1e-6]
    assert len(floor_tags) == 4

    b = load_scene("tank")
    assert b.shape_count == len(tank.meshes) and b.corl_scene.kind == "tank"
    assert all(body == -1 for body in b.shape_body)
    bc = load_scene("tank", collision=True)
    import newton

    flags = np.array(bc.shape_flags)
    collide = [m.collide for m in tank.meshes]
    assert np.all(((flags & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0) == collide)
    assert np.all((np.array(b.shape_flags) & int(newton.ShapeFlags.COLLIDE_SHAPES)) == 0)


def test_simulator_accepts_scene_builder():
    import warp as wp

    from corl_warp import Simulator, model_from_effects
    from corl_warp.scenes.reef import load_scene

    wp.config.quiet = True
    sim = Simulator(model_from_effects(["buoyancy"]), 2, device="cpu", scene_builder=load_scene("tank"))
    sw = sim.newton_model.shape_world.numpy()
    assert (sw == -1).sum() == len(load_scene("tank").corl_scene.meshes)
    sim.step(2)
    assert sim.states().shape == (2, 13)


def test_request_stop_ends_a_running_replay(log_csv, monkeypatch):
    """The CLI's SIGTERM handler only calls request_stop(): the replay loop must end at its next frame
    (a flag, not an exception that library code could swallow) and the server must close."""
    from corl_warp.viewer import core
    from corl_warp.viewer.replay import replay_logs

    monkeypatch.setattr(core, "_STOP", threading.Event())  # this test's flag only
    viewer = core.VehicleViewer(port=0, verbose=False)
    port = viewer.port
    result = {}
    runner = threading.Thread(target=lambda: result.update(replay_logs([log_csv], viewer=viewer, duration=60.0)),
                              daemon=True)
    runner.start()
    try:
        http_ok(port)
        time.sleep(1.0)  # a few frames
        assert runner.is_alive() and viewer.is_running()
        t0 = time.monotonic()
        core.request_stop()
        runner.join(timeout=10)
        assert not runner.is_alive(), "the replay loop did not end after request_stop()"
        assert time.monotonic() - t0 < 5.0
    finally:
        viewer.close()
        runner.join(timeout=10)
    assert result["frames"] > 0 and result["seconds"] < 30.0, result
    assert not port_open(port)
