"""VehicleViewer: Newton's ViewerViser with the vehicle, a scene, missions, trails and thrust.

Scene node names (viser), useful to find things in the browser or in a websocket stream:
``/scene/<mesh>`` (scene meshes), ``/model/shapes/...`` (vehicles, drawn by Newton from the
model), ``/goals/wp_<k>`` (goal triads), ``/goals/points``, ``/path``, ``/trail/<name>``,
``/track/<name>`` (whole logged path), ``/thrust/<name>``.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ..errors import InputError
from ..missions import Pattern
from ..rotations import quat_rotate

__all__ = ["VehicleViewer", "VEHICLE_COLORS", "body_poses", "thruster_lines", "request_stop"]

# Set by request_stop(): every viewer loop (they all run ``while viewer.is_running()``) ends at its
# next frame. A stop request is a flag, not an exception raised from a signal handler: an exception
# raised at an arbitrary point can land inside library code that swallows it (seen: a SIGTERM mapped
# to KeyboardInterrupt was lost and the replay loop ran on).
_STOP = threading.Event()


def request_stop() -> None:
    """Ask every running viewer loop to end cleanly at its next frame (safe in a signal handler)."""
    _STOP.set()

VEHICLE_COLORS = ((0.95, 0.75, 0.15), (0.20, 0.80, 0.95), (0.95, 0.35, 0.75), (0.55, 0.95, 0.35))
GOAL_COLOR = (0.15, 0.95, 0.35)
ACTIVE_GOAL_COLOR = (1.0, 0.25, 0.2)
PATH_COLOR = (0.95, 0.95, 0.95)
THRUST_SCALE = 0.03  # [m/N] length of a thrust arrow per newton


def body_poses(states: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(N, 7) Newton ``body_q`` (body ORIGIN position, quat xyzw) from states (N, 13) whose
    position is the COM."""
    states = np.atleast_2d(states)
    q = states[:, 3:7] / np.linalg.norm(states[:, 3:7], axis=1, keepdims=True)
    origin = states[:, 0:3] - quat_rotate(q, np.broadcast_to(com, (len(q), 3)))
    return np.concatenate([origin, q], axis=1).astype(np.float32)


def thruster_lines(vehicle, states: np.ndarray, thrust: np.ndarray, scale: float = THRUST_SCALE):
    """Thrust arrows: (starts, ends, colors), each (N * T, 3). A line runs from the thrust
    point along -direction (the jet), ``scale`` m per newton; orange forward, blue reverse."""
    states, thrust = np.atleast_2d(states), np.atleast_2d(thrust)
    q = states[:, None, 3:7] / np.linalg.norm(states[:, None, 3:7], axis=2, keepdims=True)
    q = np.broadcast_to(q, (len(states), vehicle.num_thrusters, 4))
    r = np.broadcast_to(vehicle.thruster_pos - vehicle.com, q.shape[:2] + (3,))
    d = np.broadcast_to(vehicle.thruster_dir, q.shape[:2] + (3,))
    p = states[:, None, 0:3] + quat_rotate(q, r)
    end = p - quat_rotate(q, d) * (thrust[..., None] * scale)
    col = np.where(thrust[..., None] >= 0, (1.0, 0.12, 0.0), (0.0, 0.12, 1.0))
    return p.reshape(-1, 3), end.reshape(-1, 3), col.reshape(-1, 3)


def _varr(a):
    import warp as wp

    return wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=wp.vec3, device="cpu")


def _iarr(a):
    import warp as wp

    return wp.array(np.ascontiguousarray(a, dtype=np.int32).reshape(-1), dtype=wp.int32, device="cpu")


def _color_parts(mesh, max_colors: int):
    """Split a mesh's faces into groups of similar colour: [(suffix, faces, rgb)]."""
    fc = mesh.colors[mesh.faces].mean(axis=1)
    if np.ptp(fc, axis=0).max() < 1e-3:
        return [("", mesh.faces, tuple(float(c) for c in fc[0]))]
    lum = fc @ np.array([0.3, 0.59, 0.11])
    edges = np.quantile(lum, np.linspace(0, 1, max_colors + 1)[1:-1])
    bins = np.searchsorted(np.unique(edges), lum)
    parts = []
    for k in np.unique(bins):
        sel = bins == k
        parts.append((f"/{k}", mesh.faces[sel], tuple(float(c) for c in fc[sel].mean(axis=0))))
    return parts


def _check_port(host: str, port: int) -> None:
    """Refuse a port that is in use (viser would move to the next free one without saying so)."""
    import errno
    import socket

    if not port:
        return
    if not (isinstance(port, int) and 0 < port <= 65535):
        raise InputError(f"port must be 0..65535, got {port!r}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise InputError(f"host '{host}': cannot be resolved ({e.strerror})") from None
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
        try:
            s.bind(addr)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise InputError(f"port {port} on {host} is in use; pass --port 0 for any free port, "
                                 f"or another one") from None
            raise InputError(f"cannot serve on {host}:{port} ({e.strerror})") from None


class VehicleViewer:
    """A browser viewer (viser) for vehicles in a scene. Headless: it serves a page and never
    opens a window; the URL is printed. ``close()`` stops the server and frees the port.

    Args:
        host: address to bind (default loopback only).
        port: TCP port (0: any free port; ``.port`` tells which).
        title: page title.
        viewer: wrap an existing ``newton.viewer.ViewerViser`` instead of starting a server.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, title: str = "corl-warp", verbose: bool = True,
                 viewer=None):
        import newton.viewer

        made = viewer is None
        if made:
            _check_port(host, port)
            viewer = newton.viewer.ViewerViser(host=host, port=port, verbose=False, label=title)
        self.viewer = viewer  # the newton.viewer.ViewerViser underneath (given, or made here)
        self.server = self.viewer.server
        self.host = host
        self.port = int(self.server.get_port())
        if made and port and self.port != int(port):  # taken since the check: never move silently
            self.server.stop()
            raise InputError(f"port {port} on {host} is in use; pass --port 0 for any free port, or another one")
        self.url = f"http://{host}:{self.port}/"
        if verbose:
            print(f"corl-warp viewer: {self.url}", flush=True)
        self.vehicle = None
        self.state = None
        self.follow_offset = np.array([-4.0, -4.5, 3.2])  # [m] camera position relative to the vehicle
        self._follow_smoothed = None
        self._cam_time = 0.0
        self._numbers: dict[str, object] = {}
        self._trails: dict[str, np.ndarray] = {}
        self._goal_count = 0
        self._active_goal = None
        gui = self.server.gui
        with gui.add_folder("Camera", order=1.0):
            self.follow = gui.add_checkbox("Follow vehicle", initial_value=True)
        self._panel_folder = gui.add_folder("Vehicle", order=2.0)

    # -- model and scene -----------------------------------------------------------------
    def set_vehicles(self, vehicle, count: int = 1, model=None, colors=VEHICLE_COLORS):
        """Show ``count`` copies of ``vehicle`` drawn by Newton from ``model`` (default: a new
        model with ``count`` worlds); copy ``i`` gets ``colors[i]``."""
        from ..scenes.worlds import build_worlds

        self.vehicle = vehicle
        if model is None:
            model = build_worlds(vehicle, count, "cpu")
        self.model = model
        self.viewer.set_model(model)
        self.viewer.set_world_offsets((0.0, 0.0, 0.0))
        if colors:
            shape_world = model.shape_world.numpy()
            c = model.shape_color.numpy()
            for w in range(min(count, model.world_count)):
                c[shape_world == w] = colors[w % len(colors)]
            model.shape_color.assign(c)
        self.state = model.state()
        return model

    def show_scene(self, scene, prefix: str = "/scene", underwater: bool = True, max_colors: int = 8):
        """Draw a :class:`~corl_warp.scenes.reef.Scene`'s meshes (``/scene/<mesh>``).

        A mesh whose vertex colours vary is split into at most ``max_colors`` single-colour
        parts (``/scene/<mesh>/<k>``), by face brightness: viser's single-colour meshes shade
        reliably in every browser. ``underwater``: blue-green fog and background.
        """
        sc = self.server.scene
        sc.add_light_hemisphere("/lights/hemisphere", sky_color=(215, 235, 255), ground_color=(150, 130, 100),
                                intensity=0.6)
        if underwater:
            water = np.array([0.55, 0.75, 0.82])
            sc.configure_fog(14.0, 60.0, color=tuple(float(c) for c in water))
            grad = np.linspace(1.15, 0.70, 64)[:, None, None] * water[None, None, :]
            sc.set_background_image((np.clip(np.repeat(grad, 4, axis=1), 0, 1) * 255).astype(np.uint8), format="png")
        for m in scene.meshes:
            for name, f, color in _color_parts(m, max_colors):
                self.viewer.log_mesh(f"{prefix}/{m.name}{name}", _varr(m.vertices),
                                     _iarr(f), color=color, roughness=0.85, metallic=0.0)

    def show_pattern(self, pattern: Pattern, triad: float = 0.35):
        """Goal poses (axis triads and spheres) and the path through them."""
        for k, w in enumerate(pattern.waypoints):
            q = w.quat
            self.server.scene.add_frame(f"/goals/wp_{k}", wxyz=(q[3], q[0], q[1], q[2]), position=tuple(w.position),
                                        axes_length=triad, axes_radius=triad * 0.06, origin_radius=triad * 0.1)
        self._goal_count = pattern.num_segments
        self._pattern = pattern
        path = pattern.path()
        self.viewer.log_lines("/path", _varr(path[:-1]), _varr(path[1:]), PATH_COLOR, width=0.03)
        self.set_active_goal(0)

    def set_active_goal(self, k: int | None):
        """Highlight goal ``k`` (None: none)."""
        if self._goal_count == 0 or k == self._active_goal:
            return
        self._active_goal = k
        pts = np.array([w.position for w in self._pattern.waypoints])
        cols = np.tile(GOAL_COLOR, (len(pts), 1))
        if k is not None and 0 <= k < len(pts):
            cols[k] = ACTIVE_GOAL_COLOR
        self.viewer.log_points("/goals/points", _varr(pts), radii=0.09, colors=_varr(cols))

    # -- panel ---------------------------------------------------------------------------
    def add_number(self, label: str, value: float = 0.0, precision: int = 3):
        with self._panel_folder:
            self._numbers[label] = self.server.gui.add_number(label, initial_value=float(value), disabled=True,
                                                              step=10.0 ** -precision)
        return self._numbers[label]

    def add_text(self, label: str, value: str):
        with self._panel_folder:
            self._numbers[label] = self.server.gui.add_text(label, initial_value=str(value), disabled=True)
        return self._numbers[label]

    def set_numbers(self, **values):
        """Update panel entries by label (labels with spaces: pass a dict via ``**{...}``)."""
        for k, v in values.items():
            h = self._numbers.get(k)
            if h is not None:
                h.value = round(float(v), 3) if not isinstance(v, str) else v

    # -- per frame -----------------------------------------------------------------------
    def begin(self, t: float):
        self.viewer.begin_frame(float(t))

    def end(self):
        self.viewer.end_frame()

    def log_vehicles(self, states: np.ndarray):
        """Place the vehicles at states (N, 13) (COM position, quat xyzw, ...)."""
        self.state.body_q.assign(body_poses(states, self.vehicle.com))
        self.viewer.log_state(self.state)

    def log_state(self, state):
        """Draw a Newton state of the model set with :meth:`set_vehicles` (e.g. a Simulator's)."""
        self.viewer.log_state(state)

    def log_path(self, name: str, points: np.ndarray, color, width: float = 0.02):
        """A polyline ``points`` (n, 3); keep n fixed between calls for in-place updates."""
        points = np.asarray(points, dtype=np.float32)
        if len(points) < 2:
            return
        self.viewer.log_lines(name, _varr(points[:-1]), _varr(points[1:]), tuple(color), width=width)

    def push_trail(self, name: str, x: np.ndarray, color, length: int = 400, min_step: float = 0.02):
        """Append a position to the trail ``name`` (a fixed-length ring, drawn as a polyline)."""
        x = np.asarray(x, dtype=np.float32)[:3]
        tr = self._trails.get(name)
        if tr is None:
            tr = np.repeat(x[None], length, axis=0)
        elif np.linalg.norm(tr[-1] - x) >= min_step:
            tr = np.concatenate([tr[1:], x[None]])
        self._trails[name] = tr
        self.log_path(f"/trail/{name}", tr, color, width=0.04)

    def clear_trails(self) -> None:
        """Forget every trail (the next :meth:`push_trail` of a name starts it afresh)."""
        self._trails = {}

    def set_trail(self, name: str, points: np.ndarray, color, length: int = 400):
        """Replace the trail ``name`` by ``points`` (resampled to ``length`` points)."""
        points = np.asarray(points, dtype=np.float32)
        if len(points) == 0:
            return
        idx = np.linspace(0, len(points) - 1, length).round().astype(int)
        self._trails[name] = points[idx]
        self.log_path(f"/trail/{name}", points[idx], color, width=0.04)

    def log_thrust(self, name: str, states: np.ndarray, thrust: np.ndarray):
        """Thrust arrows of every thruster of vehicles ``states`` (N, 13), thrust [N] (N, T)."""
        s, e, c = thruster_lines(self.vehicle, states, thrust)
        self.viewer.log_lines(f"/thrust/{name}", _varr(s), _varr(e), _varr(c), width=0.06)

    def follow_camera(self, x: np.ndarray, rate_hz: float = 8.0, smoothing: float = 0.3, force: bool = False):
        """Point every client's camera at ``x`` from ``follow_offset`` (if "Follow vehicle" is on)."""
        if not (self.follow.value or force):
            return
        x = np.asarray(x, dtype=np.float64)[:3]
        self._follow_smoothed = x if self._follow_smoothed is None or force else \
            self._follow_smoothed + smoothing * (x - self._follow_smoothed)
        now = time.monotonic()
        if not force and now - self._cam_time < 1.0 / rate_hz:
            return
        self._cam_time = now
        look = self._follow_smoothed
        pos = look + self.follow_offset
        up = np.array([0.0, 0.0, 1.0])
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = pos, look, up
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.position = pos
                client.camera.look_at = look
                client.camera.up_direction = up

    def is_running(self) -> bool:
        return not _STOP.is_set() and self.viewer.is_running()

    def close(self):
        """Stop the server (frees the port)."""
        self.viewer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
