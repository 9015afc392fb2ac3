"""Replay trajectory logs (docs/spec/data-formats.md) in the viewer, with a time slider."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..missions import Pattern, track
from ..thrust import thrust_curve
from .core import VEHICLE_COLORS, VehicleViewer

__all__ = ["LogTrack", "load_track", "replay_logs", "ReplayApp"]

MAX_TRACK_SEGMENTS = 2000  # the whole logged path, decimated
TRAIL_SECONDS = 20.0  # [s] trail behind each vehicle
TRAIL_POINTS = 400


@dataclass
class LogTrack:
    """One log as arrays: t [s] from 0, states (n, 13) (x y z, quat xyzw, u v w p q r), commands (n, T)."""

    name: str
    t: np.ndarray
    states: np.ndarray
    cmd: np.ndarray
    effort: np.ndarray  # (n,) cumulative ZOH control effort up to each row [s]

    def index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))


def _read(path: Path):
    try:
        from ..io.logs import read_log
    except ImportError:  # pragma: no cover - the reader ships with the package
        import pandas as pd

        return pd.read_csv(path) if path.suffix != ".parquet" else pd.read_parquet(path)
    return read_log(path)


def load_track(path: str | Path, trial: str | None = None) -> LogTrack:
    """Read a log (validated by :func:`corl_warp.io.logs.read_log`); a multi-trial log gives
    its first trial unless ``trial`` names one."""
    path = Path(path)
    df = _read(path)
    if "trial" in df.columns:
        trials = list(dict.fromkeys(df["trial"].astype(str)))
        pick = trials[0] if trial is None else str(trial)
        df = df[df["trial"].astype(str) == pick]
    cmd_cols = sorted((c for c in df.columns if c.startswith("cmd") and c[3:].isdigit()), key=lambda c: int(c[3:]))
    t = df["t"].to_numpy(float)
    t = t - t[0]
    states = df[["x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "w", "p", "q", "r"]].to_numpy(np.float64)
    cmd = df[cmd_cols].to_numpy(np.float64) if cmd_cols else np.zeros((len(t), 0))
    inc = np.concatenate([[0.0], np.sum(cmd[:-1] ** 2, axis=1) * np.diff(t)]) if len(cmd_cols) else np.zeros(len(t))
    return LogTrack(path.stem, t, states, cmd, np.cumsum(inc))


class ReplayApp:
    """Replay one or more logs in a :class:`VehicleViewer` (GUI: time slider, play/pause, speed)."""

    def __init__(self, viewer: VehicleViewer, tracks: list[LogTrack], vehicle, scene=None, pattern: Pattern | None = None,
                 drag_model: str = "(log: measured)"):
        self.v, self.tracks, self.vehicle, self.pattern = viewer, tracks, vehicle, pattern
        viewer.set_vehicles(vehicle, len(tracks))
        if scene is not None:
            viewer.show_scene(scene)
        self.missions = []
        if pattern is not None:
            viewer.show_pattern(pattern)
            self.missions = [track(pattern, tr.t, tr.states[:, 0:3], tr.states[:, 3:7], tr.cmd) for tr in tracks]
        for i, tr in enumerate(tracks):
            step = max(1, len(tr.t) // MAX_TRACK_SEGMENTS)
            pts = tr.states[::step, 0:3]
            viewer.log_path(f"/track/{i}_{tr.name}", np.vstack([pts, tr.states[-1:, 0:3]]),
                            np.asarray(VEHICLE_COLORS[i % len(VEHICLE_COLORS)]) * 0.6, width=0.01)
        self.t_end = float(max(tr.t[-1] for tr in tracks))
        dt = float(np.median(np.diff(tracks[0].t))) if len(tracks[0].t) > 1 else 0.02
        gui = viewer.server.gui
        with gui.add_folder("Replay", order=0.5):
            self.slider = gui.add_slider("time [s]", min=0.0, max=max(self.t_end, dt), step=dt, initial_value=0.0)
            self.play = gui.add_button("Pause")
            self.speed = gui.add_dropdown("speed", options=("0.25", "0.5", "1", "2", "5", "10"), initial_value="1")
        self.playing = True
        self.t = 0.0
        self._scrubbed = None

        @self.slider.on_update
        def _(event):
            if event.client_id is not None:  # a user scrubbed; programmatic updates have no client
                self._scrubbed = float(self.slider.value)

        @self.play.on_click
        def _(_event):
            self.playing = not self.playing
            self.play.label = "Pause" if self.playing else "Play"

        names = [tr.name for tr in tracks]
        viewer.add_text("logs", ", ".join(names))
        viewer.add_text("drag model", drag_model)
        for i, tr in enumerate(tracks):
            sfx = f" [{i + 1}]" if len(tracks) > 1 else ""
            viewer.add_number(f"speed{sfx} [m/s]")
            viewer.add_number(f"distance to goal{sfx} [m]")
            viewer.add_number(f"control effort{sfx} [s]")

    def render(self, t: float):
        v = self.v
        v.begin(t)
        rows = [tr.index(t) for tr in self.tracks]
        states = np.array([tr.states[i] for tr, i in zip(self.tracks, rows)])
        v.log_vehicles(states)
        numbers = {}
        for k, (tr, i) in enumerate(zip(self.tracks, rows)):
            sfx = f" [{k + 1}]" if len(self.tracks) > 1 else ""
            lo = tr.index(t - TRAIL_SECONDS)
            v.set_trail(f"{k}", tr.states[lo:i + 1, 0:3], VEHICLE_COLORS[k % len(VEHICLE_COLORS)], TRAIL_POINTS)
            if tr.cmd.shape[1] == self.vehicle.num_thrusters:
                v.log_thrust(f"{k}", tr.states[i], thrust_curve(self.vehicle, tr.cmd[i]))
            numbers[f"speed{sfx} [m/s]"] = np.linalg.norm(tr.states[i, 7:10])
            numbers[f"control effort{sfx} [s]"] = tr.effort[i]
            if self.missions:
                goal = self._goal_index(self.missions[k], i)
                numbers[f"distance to goal{sfx} [m]"] = np.linalg.norm(
                    self.pattern.waypoints[goal].position - tr.states[i, 0:3])
                if k == 0:
                    v.set_active_goal(goal)
        v.set_numbers(**numbers)
        v.follow_camera(states[0, 0:3])
        v.end()

    def _goal_index(self, result, row: int) -> int:
        for s in result.segments:
            if row < s.rows[1]:
                return s.index
        return min(len(result.segments), self.pattern.num_segments - 1)

    def run(self, duration: float | None = None, fps: float = 30.0, loop: bool = True) -> dict:
        """Play until closed (or ``duration`` s of wall time). ``fps`` 0: as fast as possible.
        Returns {"frames", "seconds", "fps"}."""
        start = time.perf_counter()
        try:
            frames = self._loop(duration, fps, loop, start)
        except KeyboardInterrupt:  # Ctrl-C: stop cleanly (SIGTERM: core.request_stop)
            frames = self._frames
        secs = time.perf_counter() - start
        return {"frames": frames, "seconds": secs, "fps": frames / secs if secs > 0 else 0.0}

    def _loop(self, duration, fps, loop, start) -> int:
        self._frames = frames = 0
        last = start
        while self.v.is_running():
            now = time.perf_counter()
            if duration is not None and now - start >= duration:
                break
            if self._scrubbed is not None:
                self.t, self._scrubbed = self._scrubbed, None
            elif self.playing:
                self.t += (now - last) * float(self.speed.value)
                if self.t > self.t_end:
                    self.t = 0.0 if loop else self.t_end
            last = now
            self.render(self.t)
            if frames % 3 == 0:
                self.slider.value = round(min(self.t, self.t_end), 6)
            frames += 1
            self._frames = frames
            if fps > 0:
                time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - now)))
        return frames


def replay_logs(paths, scene=None, pattern: Pattern | None = None, vehicle=None, host: str = "127.0.0.1",
                port: int = 8080, duration: float | None = None, fps: float = 30.0, start_time: float = 0.0,
                drag_model: str = "(log: measured)", viewer: VehicleViewer | None = None) -> dict:
    """Replay logs ``paths`` (one or two, in different colours) in a viewer until it is closed
    or ``duration`` s pass; returns the frame statistics of :meth:`ReplayApp.run`."""
    from ..assets import REFERENCE_VEHICLE
    from ..vehicle import load_vehicle

    if vehicle is None:
        vehicle = load_vehicle(REFERENCE_VEHICLE)
    tracks = [load_track(p) for p in paths]
    own = viewer is None
    viewer = viewer or VehicleViewer(host=host, port=port, title="corl-warp replay")
    try:
        app = ReplayApp(viewer, tracks, vehicle, scene, pattern, drag_model)
        app.t = float(start_time)
        app.render(app.t)
        viewer.follow_camera(tracks[0].states[tracks[0].index(app.t), 0:3], force=True)
        return app.run(duration, fps)
    finally:
        if own:
            viewer.close()
