"""A :class:`~hopper_rl.record.base.Recorder` that writes a Rerun recording (``.rrd``).

Cost model (rerun-sdk 0.41, this machine): one ``rec.log`` of a scalar costs ~41 us, while
``send_columns`` sends thousands of rows in about a millisecond. Episode metrics are therefore
buffered and sent as columns; only rare things (greedy evaluations, every k-th trajectory) use
``rec.log``.

Entities:

- ``map/image`` (static RGB level map), ``map/start``, ``map/goal``, ``map/perturbed`` (crosses),
  ``map/oracle`` (static min-energy path), ``map/trajectory`` and ``map/greedy`` (per episode);
- ``terrain3d/mesh``, ``terrain3d/oracle``, ``terrain3d/greedy``, ``terrain3d/start|goal``;
- for a map on a real body (``terrain=body``): ``body3d/mesh`` (the whole body, km),
  ``body3d/window`` (the site window's edge on the surface), ``body3d/oracle``, ``body3d/greedy``
  and ``body3d/start|goal`` draped on it, in a "body" view beside the level map;
- ``metrics/<name>`` scalars on the ``episode`` and ``frame`` sequence timelines, and
  ``eval/energy``, ``eval/reached`` at each greedy evaluation.
"""

from __future__ import annotations

import atexit
import logging
import math
import pathlib
import socket
import subprocess
import time
import uuid
from urllib.parse import quote, urlparse

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hopper_rl.errors import HopperError
from hopper_rl.record import colours as pal
from hopper_rl.record.base import Recorder
from hopper_rl.record.geometry import (
    BodyScene,
    Mesh,
    body_path,
    body_scene,
    cell_centres,
    crosses,
    path_3d,
    terrain_mesh,
)
from hopper_rl.terrain.level_map import Cell, Terrain

log = logging.getLogger(__name__)

APPLICATION_ID = "hopper_rl"
MODES = ("save", "spawn", "connect", "serve")

# metric name -> (row key, line colour). success_rate is derived here, not sent by the loop.
METRICS: dict[str, tuple[str, tuple[int, int, int]]] = {
    "steps": ("steps", (31, 119, 180)),
    "return": ("return", (44, 160, 44)),
    "success": ("success", (150, 150, 150)),
    "success_rate": ("success_rate", (214, 39, 40)),
    "epsilon": ("epsilon", (148, 103, 189)),
    "loss": ("loss", (255, 127, 14)),
    "qtarget": ("qtarget", (23, 190, 207)),
}
# Plots of the default blueprint (success is noisy 0/1; its rolling rate is what one reads).
PLOTS = ("steps", "return", "success_rate", "epsilon", "loss", "qtarget")

# "following" puts the time cursor on the newest data: on a finished file that is the last episode
# (latest greedy path and trajectory on the map), and it never moves again, so screenshots stay
# stable; "paused" would leave the cursor on episode 0, before any greedy path.
PLAY_STATE = "following"

DRAW_IMAGE, DRAW_ORACLE, DRAW_TRAJ, DRAW_GREEDY, DRAW_MARKS = 0.0, 10.0, 20.0, 30.0, 40.0


def recording_id_for(run_name: str) -> str:
    """Readable and unique: the run name plus a random suffix.

    Recordings with the same id are merged by the viewer, so two runs (or a rerun of one name)
    must never share one; the run name keeps multirun files recognisable side by side.
    """
    return f"{run_name}-{uuid.uuid4().hex[:12]}"


def default_blueprint(terrain_shape: tuple[int, int] | None = None,
                      body_eye: tuple[float, float, float] | None = None) -> rrb.Blueprint:
    """Map and 3-D terrain on the left, metric plots on the right; side panels collapsed.

    Collapsed panels and a time cursor that does not move once a file is loaded (see PLAY_STATE)
    make screenshots of the same file pixel-stable. ``body_eye`` (a map on a real body): the
    body's 3-D view sits beside the level map, its camera at ``body_eye`` looking at the centre.
    """
    # Line styles live in the blueprint, not in the data, so every row of metrics/<name> is an
    # episode (a static SeriesLines row there would be one more row to explain when reading back).
    series = [(f"metrics/{m}", m, METRICS[m][1]) for m in PLOTS]
    series += [("eval/energy", "greedy energy", pal.GREEDY_REACHED_COLOUR),
               ("eval/reached", "greedy reached", pal.GREEDY_FAILED_COLOUR)]
    plots = [
        rrb.TimeSeriesView(origin=entity, name=name,
                           defaults=[rr.SeriesLines(names=name, colors=[colour], widths=1.5)],
                           plot_legend=rrb.PlotLegend(visible=False),
                           axis_x=whole_run_axis())
        for entity, name, colour in series
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                _map_views(body_eye),
                rrb.Spatial3DView(origin="terrain3d", name="3-D terrain", eye_controls=_eye(terrain_shape)),
                row_shares=[1.2, 1.0],
            ),
            rrb.Grid(*plots, grid_columns=2),
            column_shares=[1.0, 1.3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="episode", play_state=PLAY_STATE),
        collapse_panels=False,
    )


def _map_views(body_eye: tuple[float, float, float] | None):  # noqa: ANN202 - a blueprint container
    level_map = rrb.Spatial2DView(origin="map", name="level map")
    if body_eye is None:
        return level_map
    body = rrb.Spatial3DView(origin="body3d", name="body", eye_controls=rrb.EyeControls3D(
        kind="Orbital", position=body_eye, look_target=(0.0, 0.0, 0.0), eye_up=(0.0, 0.0, 1.0)))
    return rrb.Horizontal(level_map, body)


def whole_run_axis() -> rrb.TimeAxis:
    """A time axis that spans the whole run: without it the viewer opens a plot on a trailing
    window around the time cursor (in a run of 11 580 episodes, about the last 1 000 were shown)."""
    whole = rr.TimeRange(start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite())
    return rrb.TimeAxis(view_range=whole)


def _eye(terrain_shape: tuple[int, int] | None) -> rrb.EyeControls3D | None:
    """Look at the map from the south (beyond the last row) and above, like Fig. 14.

    Up is -z: the 3-D data carry z = -height (see hopper_rl.record.geometry).
    """
    if terrain_shape is None:
        return None
    h, w = terrain_shape
    span = float(max(h, w))
    return rrb.EyeControls3D(
        kind="Orbital",
        position=(w / 2.0, h / 2.0 + 0.85 * span, -0.75 * span),
        look_target=(w / 2.0, h / 2.0 + 0.05 * span, 0.0),
        eye_up=(0.0, 0.0, -1.0),
    )


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_process(proc: subprocess.Popen) -> None:
    """Terminate ``proc`` if it still runs; kill it if it ignores that for 5 s."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def wait_for_port(port: int, timeout: float) -> bool:
    """Whether something listens on 127.0.0.1:port within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


def rerun_binary() -> pathlib.Path:
    """The viewer/server binary inside the rerun-sdk wheel.

    The ``rerun`` console script is a Python wrapper that spawns this binary as a child; starting
    the binary directly leaves one process to stop by its PID.
    """
    import rerun_cli

    return pathlib.Path(rerun_cli.__file__).parent / "rerun"


def _spawn_native_viewer(port: int) -> None:
    """Start (or reuse) a native viewer on ``port``, detached so it outlives the run.

    ``rec.spawn()`` looks for ``rerun`` on PATH, which holds the venv's bin only when the venv is
    activated (not for ``.venv/bin/python -m ...``), so the package's own binary is started here
    (the SDK's helper that takes a path is private). A viewer already listening is reused.
    """
    if wait_for_port(port, 0.3):
        return
    subprocess.Popen([str(rerun_binary()), "--port", str(port)], stdin=subprocess.DEVNULL,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


class RerunRecorder(Recorder):
    def __init__(
        self,
        path: pathlib.Path | str,
        run_name: str,
        *,
        mode: str = "save",
        trajectory_every: int = 10,
        flush_every: int = 500,
        connect_url: str = "rerun+http://127.0.0.1:9876/proxy",
        serve_port: int = 9090,
        success_window: int = 100,
    ) -> None:
        if mode not in MODES:
            raise HopperError(f"record.mode must be one of off, {', '.join(MODES)}; got {mode!r}")
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.run_name = run_name
        self.mode = mode
        self.trajectory_every = int(trajectory_every)
        self.flush_every = max(1, int(flush_every))
        self.success_window = max(1, int(success_window))
        self.viewer_url: str | None = None
        self.trajectories_logged = 0
        self.rows_sent = 0
        self._buffer: list[dict] = []
        self._success_tail = np.zeros(0, dtype=np.float64)  # last window-1 successes, for the rate
        self._mesh: Mesh | None = None
        self._body: BodyScene | None = None
        self._server: subprocess.Popen | None = None
        self._closed = False

        self.recording_id = recording_id_for(run_name)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        # Wall-clock and tick timelines would only clutter the timeline list: all data is placed
        # on "episode"/"frame" explicitly (or is static).
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        self.rec = rec
        self._open_sinks(connect_url, serve_port)
        rec.send_recording_name(run_name)
        # A run killed by an exception still gets a complete file; close() unregisters this.
        atexit.register(self.close)

    # -- sinks ---------------------------------------------------------------------------------
    def _open_sinks(self, connect_url: str, serve_port: int) -> None:
        bp = default_blueprint()
        file_sink = rr.FileSink(str(self.path))
        if self.mode == "save":
            self.rec.set_sinks(file_sink, default_blueprint=bp)
            return
        if self.mode == "connect":
            self.rec.set_sinks(rr.GrpcSink(connect_url), file_sink, default_blueprint=bp)
            return
        if self.mode == "spawn":
            port = urlparse(connect_url).port or 9876
            _spawn_native_viewer(port)
            url = f"rerun+http://127.0.0.1:{port}/proxy"
            self.rec.set_sinks(rr.GrpcSink(url), file_sink, default_blueprint=bp)
            return
        # serve: rr.serve_web_viewer binds 0.0.0.0, so run the CLI's server bound to loopback.
        grpc_port = free_port()
        cmd = [str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1",
               "--web-viewer-port", str(int(serve_port)), "--port", str(grpc_port)]
        self._server = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        if not (wait_for_port(grpc_port, 15.0) and wait_for_port(int(serve_port), 5.0)):
            self._stop_server()
            raise HopperError(f"rerun web viewer did not start on 127.0.0.1:{serve_port} (port in use?)")
        grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        self.viewer_url = f"http://127.0.0.1:{int(serve_port)}/?url={quote(grpc_url, safe='')}"
        log.info("rerun web viewer: %s", self.viewer_url)
        self.rec.set_sinks(rr.GrpcSink(grpc_url), file_sink, default_blueprint=bp)

    def _stop_server(self) -> None:
        proc, self._server = self._server, None
        if proc is not None:
            stop_process(proc)

    # -- static scene --------------------------------------------------------------------------
    def start(self, terrain: Terrain, oracle_path: list[Cell] | None) -> None:
        if self._closed:
            return
        rec = self.rec
        h, w = terrain.levels.shape
        rec.send_property(
            "terrain",
            rr.AnyValues(name=terrain.name, width=w, height=h, start=list(terrain.start),
                         goal=list(terrain.goal), perturbed=len(terrain.perturbed)),
        )
        rec.log("map/image", rr.Image(pal.level_colours(terrain.levels), draw_order=DRAW_IMAGE), static=True)
        rec.log("map/start", rr.Points2D(cell_centres([terrain.start]), radii=0.45,
                                         colors=[pal.START_COLOUR], labels=["start"],
                                         draw_order=DRAW_MARKS), static=True)
        rec.log("map/goal", rr.Points2D(cell_centres([terrain.goal]), radii=0.45,
                                        colors=[pal.GOAL_COLOUR], labels=["target"],
                                        draw_order=DRAW_MARKS), static=True)
        if terrain.perturbed:
            rec.log("map/perturbed", rr.LineStrips2D(crosses(terrain.perturbed), radii=0.06,
                                                     colors=[pal.PERTURBED_COLOUR],
                                                     draw_order=DRAW_MARKS), static=True)
        # The 3-D camera depends on the map size, known only now: replace the default blueprint
        # given to the sinks at open time by one with the camera placed for this map.
        site = getattr(terrain, "site", None)
        self._body = body_scene(site) if site is not None else None
        rec.send_blueprint(default_blueprint((h, w), None if self._body is None else self._body.eye),
                           make_active=True, make_default=True)
        if self._body is not None:
            self._log_body(terrain, oracle_path)
        mesh = terrain_mesh(terrain)
        self._mesh = mesh
        # x right (columns), y back (rows grow towards the viewer), z down: right-handed, so the
        # map is not mirrored; heights are -z.
        rec.log("terrain3d", rr.ViewCoordinates.RBD, static=True)
        rec.log("terrain3d/mesh", rr.Mesh3D(
            vertex_positions=mesh.positions, triangle_indices=mesh.triangles,
            vertex_normals=mesh.normals, vertex_colors=mesh.colours,
            face_rendering=rr.components.MeshFaceRendering.DoubleSided,
        ), static=True)
        rec.log("terrain3d/start", rr.Points3D(path_3d([terrain.start], mesh), radii=0.4,
                                               colors=[pal.START_COLOUR]), static=True)
        rec.log("terrain3d/goal", rr.Points3D(path_3d([terrain.goal], mesh), radii=0.4,
                                              colors=[pal.GOAL_COLOUR]), static=True)
        if oracle_path:
            rec.log("map/oracle", rr.LineStrips2D([cell_centres(oracle_path)], radii=0.3,
                                                  colors=[pal.ORACLE_COLOUR], labels=["oracle"],
                                                  show_labels=False, draw_order=DRAW_ORACLE), static=True)
            rec.log("terrain3d/oracle", rr.LineStrips3D([path_3d(oracle_path, mesh)], radii=0.15,
                                                        colors=[pal.ORACLE_COLOUR]), static=True)

    def _log_body(self, terrain: Terrain, oracle_path: list[Cell] | None) -> None:
        """The whole body (km, z up: the model's own frame is right-handed), the window, the marks."""
        rec, b = self.rec, self._body
        rec.log("body3d", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("body3d/mesh", rr.Mesh3D(vertex_positions=b.positions, triangle_indices=b.triangles,
                                         vertex_normals=b.normals, albedo_factor=pal.BODY_COLOUR), static=True)
        rec.log("body3d/window", rr.LineStrips3D([b.outline], radii=rr.Radius.ui_points(2.0),
                                                 colors=[pal.WINDOW_COLOUR]), static=True)
        rec.log("body3d/start", rr.Points3D(body_path([terrain.start], b), radii=rr.Radius.ui_points(6.0),
                                            colors=[pal.START_COLOUR]), static=True)
        rec.log("body3d/goal", rr.Points3D(body_path([terrain.goal], b), radii=rr.Radius.ui_points(6.0),
                                           colors=[pal.GOAL_COLOUR]), static=True)
        if oracle_path:
            rec.log("body3d/oracle", rr.LineStrips3D([body_path(oracle_path, b)], radii=rr.Radius.ui_points(3.0),
                                                     colors=[pal.ORACLE_COLOUR]), static=True)

    # -- episode metrics ----------------------------------------------------------------------
    def log_episodes(self, rows: list[dict]) -> None:
        if self._closed or not rows:
            return
        self._buffer.extend(rows)
        if len(self._buffer) >= self.flush_every:
            self._send_buffer()

    def _send_buffer(self) -> None:
        rows, self._buffer = self._buffer, []
        if not rows:
            return
        episode = np.array([r["episode"] for r in rows], dtype=np.int64)
        frame = np.array([r["frames"] for r in rows], dtype=np.int64)
        # A list comprehension into np.array is the fastest pure-Python route here; a missing key
        # (None) becomes NaN and bools become 0/1.
        values = {
            key: np.array([r.get(key) for r in rows], dtype=np.float64)
            for key, _ in METRICS.values() if key != "success_rate"
        }
        values["success_rate"] = self._success_rate(values["success"])
        for name, (key, _) in METRICS.items():
            v = values[key]
            # A NaN (e.g. the loss before learning starts) carries nothing to plot; drop the row.
            keep = np.isfinite(v)
            if not keep.any():
                continue
            if not keep.all():
                ep, fr, v = episode[keep], frame[keep], v[keep]
            else:
                ep, fr = episode, frame
            self.rec.send_columns(
                f"metrics/{name}",
                indexes=[rr.TimeColumn("episode", sequence=ep), rr.TimeColumn("frame", sequence=fr)],
                columns=rr.Scalars.columns(scalars=v),
            )
        self.rows_sent += len(rows)

    def _success_rate(self, success: np.ndarray) -> np.ndarray:
        """Rolling mean of success over the last ``success_window`` episodes (fewer at the start)."""
        s = np.where(np.isfinite(success), success, 0.0)
        # The tail holds the previous min(seen, window - 1) values, so windows span batches.
        full = np.concatenate([self._success_tail, s])
        csum = np.concatenate([[0.0], np.cumsum(full)])
        p = np.arange(len(self._success_tail), len(full))
        lo = np.maximum(0, p - self.success_window + 1)
        rate = (csum[p + 1] - csum[lo]) / (p + 1 - lo)
        self._success_tail = full[len(full) - (self.success_window - 1):] if self.success_window > 1 else full[:0]
        return rate

    # -- paths ---------------------------------------------------------------------------------
    def log_trajectory(self, episode: int, frames: int, cells: list[Cell]) -> None:
        if self._closed or self.trajectory_every <= 0 or episode % self.trajectory_every != 0 or not cells:
            return
        self._set_time(episode, frames)
        self.rec.log("map/trajectory", rr.LineStrips2D([cell_centres(cells)], radii=0.12,
                                                       colors=[pal.TRAJECTORY_COLOUR],
                                                       draw_order=DRAW_TRAJ))
        self.trajectories_logged += 1

    def log_greedy(
        self, episode: int, frames: int, path: list[Cell], reached: bool, energy: float | None
    ) -> None:
        if self._closed:
            return
        self._set_time(episode, frames)
        colour = pal.GREEDY_REACHED_COLOUR if reached else pal.GREEDY_FAILED_COLOUR
        label = f"greedy @ {episode}: " + ("reached" if reached else "not reached")
        if energy is not None and math.isfinite(energy):
            label += f", energy {energy:.3g}"
        if path:
            # Narrower than the oracle's line in 2-D (a white edge shows where they agree) and wider in
            # 3-D (tubes: the thinner one would vanish inside the other).
            self.rec.log("map/greedy", rr.LineStrips2D([cell_centres(path)], radii=0.17, colors=[colour],
                                                       labels=[label], show_labels=False,
                                                       draw_order=DRAW_GREEDY))
            if self._mesh is not None:
                self.rec.log("terrain3d/greedy", rr.LineStrips3D([path_3d(path, self._mesh)], radii=0.25,
                                                                 colors=[colour]))
            if self._body is not None:
                self.rec.log("body3d/greedy", rr.LineStrips3D([body_path(path, self._body)],
                                                              radii=rr.Radius.ui_points(2.0), colors=[colour]))
        else:
            # Without a path the views would keep showing the previous evaluation's one.
            self.rec.log("map/greedy", rr.Clear(recursive=False))
            self.rec.log("terrain3d/greedy", rr.Clear(recursive=False))
            if self._body is not None:
                self.rec.log("body3d/greedy", rr.Clear(recursive=False))
        # Evaluations are rare (tens per run), so logging these one by one costs nothing.
        self.rec.log("eval/reached", rr.Scalars(float(bool(reached))))
        if energy is not None and math.isfinite(energy):
            self.rec.log("eval/energy", rr.Scalars(float(energy)))

    def _set_time(self, episode: int, frames: int) -> None:
        self.rec.set_time("episode", sequence=int(episode))
        self.rec.set_time("frame", sequence=int(frames))

    # -- end -----------------------------------------------------------------------------------
    def close(self) -> None:
        # Set the flag first: a signal handler that calls close() while close() is running (or
        # atexit after an explicit close) then returns at once instead of writing twice.
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            self._send_buffer()
            self.rec.flush(timeout_sec=10.0)
        except Exception as exc:
            # A viewer that went away (connect/spawn/serve) must not lose the file or end the run
            # with a traceback: the file sink is finished below either way.
            log.warning("rerun: flushing the recording failed (%s); the file is still written", exc)
        finally:
            # disconnect() finishes the file (footer) and closes network sinks.
            self.rec.disconnect()
            self._stop_server()

