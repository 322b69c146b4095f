"""The Rerun recording layer: write a recording, read it back chunk by chunk, verify the file."""

from __future__ import annotations

import math
import pathlib
import socket
import subprocess
import sys
import urllib.request

import numpy as np
import pytest
from omegaconf import OmegaConf

from hopper_rl.errors import HopperError
from hopper_rl.record import Recorder, make_recorder, readback
from hopper_rl.record.colours import SEA_LEVEL, level_colours
from hopper_rl.record.geometry import blocky_mesh, path_3d, terrain_mesh
from hopper_rl.record.rerun_recorder import RerunRecorder
from hopper_rl.terrain.generators import discrete, perturb, surface_a

RERUN_CLI = pathlib.Path(sys.executable).with_name("rerun")


def rows(start: int, n: int, nan_loss_every: int = 0) -> list[dict]:
    out = []
    for ep in range(start, start + n):
        out.append({
            "episode": ep, "frames": 10 * ep + 3, "steps": ep % 7 + 1, "return": -0.1 * ep,
            "success": ep % 3 == 0, "epsilon": 1.0 / (ep + 1),
            "loss": math.nan if nan_loss_every and ep % nan_loss_every == 0 else 0.01 * ep,
            "qtarget": 0.5 * ep,
        })
    return out


def verify(path: pathlib.Path) -> None:
    res = subprocess.run([str(RERUN_CLI), "rrd", "verify", str(path)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


# One oracle-like path from start to goal, without running the planner (keeps this file light).
def staircase(t) -> list[tuple[int, int]]:
    (x, y), (gx, gy) = t.start, t.goal
    cells = [(x, y)]
    while (x, y) != (gx, gy):
        if x != gx:
            x += 1 if gx > x else -1
        else:
            y += 1 if gy > y else -1
        cells.append((x, y))
    return cells


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A full recording: 37 episode rows in uneven calls, trajectories, 3 greedy paths."""
    run_dir = tmp_path_factory.mktemp("run")
    terrain = perturb(discrete(), 2.0, seed=3)
    oracle = staircase(terrain)
    cfg = OmegaConf.create({"mode": "save", "path": "recording.rrd", "trajectory_every": 5,
                            "flush_every": 10})
    rec = make_recorder(cfg, run_dir, "unit-run")
    assert isinstance(rec, RerunRecorder)
    rec.start(terrain, oracle)
    logged: list[dict] = []
    ep = 0
    for n in (5, 12, 1, 19):  # 37 rows; crosses flush_every=10 several times
        batch = rows(ep, n, nan_loss_every=4)
        for r in batch:
            rec.log_trajectory(r["episode"], r["frames"], oracle[: 3 + r["episode"] % 5])
        rec.log_episodes(batch)
        logged += batch
        ep += n
    greedy = [oracle[:10], oracle[:20], oracle[::-1][:15]]
    for i, g in enumerate(greedy):
        rec.log_greedy(10 * (i + 1), 100 * (i + 1), g, reached=i == 1, energy=1.5 if i == 1 else None)
    rec.close()
    rec.close()  # idempotent
    return {"path": run_dir / "recording.rrd", "rows": logged, "greedy": greedy, "oracle": oracle,
            "terrain": terrain, "rec": rec}


def test_episode_rows_all_arrive(recorded):
    counts = readback.row_counts(recorded["path"])
    for name in ("steps", "return", "success", "success_rate", "epsilon", "qtarget"):
        assert counts[f"/metrics/{name}"] == 37, name
    steps = readback.scalars(recorded["path"], "metrics/steps")
    assert steps == [(r["episode"], float(r["steps"])) for r in recorded["rows"]]
    frames = readback.scalars(recorded["path"], "metrics/steps", timeline="frame")
    assert [t for t, _ in frames] == [r["frames"] for r in recorded["rows"]]


def test_nan_loss_rows_are_dropped(recorded):
    want = [(r["episode"], r["loss"]) for r in recorded["rows"] if math.isfinite(r["loss"])]
    got = readback.scalars(recorded["path"], "metrics/loss")
    assert len(got) == len(want) == 37 - 10  # episodes 0, 4, ..., 36 had NaN loss
    assert [t for t, _ in got] == [t for t, _ in want]
    np.testing.assert_allclose([v for _, v in got], [v for _, v in want])


def test_success_rate_is_a_rolling_mean_across_flushes(recorded):
    s = np.array([float(r["success"]) for r in recorded["rows"]])
    window = recorded["rec"].success_window
    want = [s[max(0, i - window + 1): i + 1].mean() for i in range(len(s))]
    got = [v for _, v in readback.scalars(recorded["path"], "metrics/success_rate")]
    np.testing.assert_allclose(got, want)


def test_trajectories_only_every_kth_episode(recorded):
    traj = readback.component_values(recorded["path"], "map/trajectory", "LineStrips2D:strips", "episode")
    assert [t for t, _ in traj] == list(range(0, 37, 5))
    assert recorded["rec"].trajectories_logged == 8


def test_last_greedy_path_reads_back(recorded):
    got = readback.component_values(recorded["path"], "map/greedy", "LineStrips2D:strips", "episode")
    assert [t for t, _ in got] == [10, 20, 30]
    (strip,) = got[-1][1]  # one line strip per row
    assert readback_cells(strip) == recorded["greedy"][-1]
    labels = readback.component_values(recorded["path"], "map/greedy", "LineStrips2D:labels", "episode")
    assert "not reached" in labels[-1][1][0] and "energy 1.5" in labels[1][1][0]
    energy = readback.scalars(recorded["path"], "eval/energy")
    assert energy == [(20, 1.5)]
    assert [v for _, v in readback.scalars(recorded["path"], "eval/reached")] == [0.0, 1.0, 0.0]
    g3 = readback.component_values(recorded["path"], "terrain3d/greedy", "LineStrips3D:strips", "episode")
    assert len(g3) == 3 and len(g3[-1][1][0]) == len(recorded["greedy"][-1])


def readback_cells(strip) -> list[tuple[int, int]]:
    return readback.cells_of(strip)


def test_static_scene(recorded):
    path, terrain = recorded["path"], recorded["terrain"]
    counts = readback.row_counts(path)
    for entity in ("/map/image", "/map/start", "/map/goal", "/map/perturbed", "/map/oracle",
                   "/terrain3d/mesh", "/terrain3d/oracle"):
        assert counts.get(entity, 0) >= 1, entity
    (oracle,) = readback.component_values(path, "map/oracle", "LineStrips2D:strips")[0][1]
    assert readback_cells(oracle) == recorded["oracle"]
    (start,) = readback.component_values(path, "map/start", "Points2D:positions")[0][1]
    assert start == [terrain.start[0] + 0.5, terrain.start[1] + 0.5]
    crosses = readback.component_values(path, "map/perturbed", "LineStrips2D:strips")[0][1]
    assert len(crosses) == 2 * len(terrain.perturbed)
    buf = readback.component_values(path, "map/image", "Image:buffer")[0][1][0]
    assert len(buf) == terrain.height * terrain.width * 3


def test_file_verifies_and_is_identified(recorded):
    from rerun.chunk import RrdReader

    verify(recorded["path"])
    reader = RrdReader(recorded["path"])
    (store,) = reader.recordings()
    assert store.application_id == "hopper_rl"
    assert store.recording_id.startswith("unit-run-")
    assert reader.blueprints(), "the default blueprint should be in the file"


def test_recording_ids_differ_per_run(tmp_path):
    ids = set()
    for name in ("a", "b", "a"):
        rec = make_recorder({"mode": "save", "path": f"{name}-{len(ids)}.rrd"}, tmp_path, name)
        ids.add(rec.recording_id)
        rec.close()
    assert len(ids) == 3


def test_mode_off_writes_nothing(tmp_path):
    rec = make_recorder({"mode": "off"}, tmp_path, "quiet")
    assert type(rec) is Recorder
    t = discrete()
    with rec:
        rec.start(t, staircase(t))
        rec.log_episodes(rows(0, 5))
        rec.log_trajectory(0, 3, [(0, 0), (1, 0)])
        rec.log_greedy(0, 3, [(0, 0)], False, None)
    rec.close()
    assert list(tmp_path.iterdir()) == []


def test_bad_mode_is_refused(tmp_path):
    with pytest.raises(HopperError, match="record.mode"):
        make_recorder({"mode": "tape"}, tmp_path, "x")


def test_all_nan_loss_and_logging_after_close(tmp_path):
    rec = make_recorder({"mode": "save", "flush_every": 3}, tmp_path, "nan")
    batch = rows(0, 7)
    for r in batch:
        r["loss"] = math.nan
    rec.log_episodes(batch)
    assert rec.rows_sent == 7  # flush_every=3 reached: sent before close
    rec.close()
    rec.log_episodes(rows(7, 4))  # after close: ignored, no error
    rec.log_greedy(9, 90, [(0, 0), (1, 0)], True, 0.1)
    rec.close()
    counts = readback.row_counts(tmp_path / "recording.rrd")
    assert counts["/metrics/steps"] == 7
    assert "/metrics/loss" not in counts
    verify(tmp_path / "recording.rrd")


def test_without_start_and_empty_greedy(tmp_path):
    rec = make_recorder({"mode": "save"}, tmp_path, "bare")
    rec.log_greedy(5, 50, [(1, 1), (2, 1)], True, 0.2)
    rec.log_greedy(6, 60, [], False, None)  # clears the previous path
    rec.close()
    verify(tmp_path / "recording.rrd")
    assert readback.row_counts(tmp_path / "recording.rrd")["/map/greedy"] == 2


def test_episode_rows_are_sent_as_columns(tmp_path):
    # Logged one by one, 10 000 rows x 7 metrics would take ~3 s (41 us each); columns take ms
    # (benchmarks/results/recording_overhead.md). What is tested is the batching that makes it
    # cheap: one send_columns per metric per 500 rows, no per-row log call; not a wall-clock time.
    rec = RerunRecorder(tmp_path / "fast.rrd", "fast", flush_every=500)
    calls: list[str] = []
    send_columns, log = rec.rec.send_columns, rec.rec.log
    rec.rec.send_columns = lambda entity, *a, **k: (calls.append(f"columns {entity}"), send_columns(entity, *a, **k))[1]
    rec.rec.log = lambda entity, *a, **k: (calls.append(f"log {entity}"), log(entity, *a, **k))[1]
    batch = rows(0, 10_000, nan_loss_every=9)
    for i in range(0, len(batch), 250):
        rec.log_episodes(batch[i:i + 250])
    rec.close()
    assert not [c for c in calls if c.startswith("log metrics/")]
    assert sorted(set(calls)) == sorted(f"columns metrics/{m}" for m in
                                        ("steps", "return", "success", "success_rate", "epsilon", "loss", "qtarget"))
    assert len(calls) == 20 * 7  # 10 000 rows / 500 per flush, 7 metrics each
    counts = readback.row_counts(tmp_path / "fast.rrd")
    assert counts["/metrics/steps"] == 10_000
    assert counts["/metrics/loss"] == 10_000 - 1112  # the NaN losses (every 9th episode) are dropped


def test_serve_mode_binds_loopback_and_saves(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rec = make_recorder({"mode": "serve", "serve_port": port}, tmp_path, "served")
    try:
        assert rec.viewer_url.startswith(f"http://127.0.0.1:{port}/?url=rerun%2Bhttp")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/index.html", timeout=10) as r:
            assert r.status == 200
        assert listening_addresses(port) == {"127.0.0.1"}
        rec.log_episodes(rows(0, 4))
    finally:
        rec.close()
    assert listening_addresses(port) == set()
    assert readback.row_counts(tmp_path / "recording.rrd")["/metrics/steps"] == 4


def listening_addresses(port: int) -> set[str]:
    """IPv4 addresses with a listening TCP socket on ``port`` (from /proc/net/tcp)."""
    proc = pathlib.Path("/proc/net/tcp")  # Linux, where this project runs: its absence is a failure
    out = set()
    for line in proc.read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        ip_hex, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            out.add(".".join(str(int(ip_hex[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def test_level_colours_follow_the_paper():
    levels = np.array([[0, 1, 2, 4], [-1, -2, -4, 0]])
    rgb = level_colours(levels).astype(int)
    assert tuple(rgb[0, 0]) == SEA_LEVEL == tuple(rgb[1, 3])
    warm, cool = rgb[0, 1:], rgb[1, :3]
    assert (warm[:, 0] > warm[:, 2]).all() and (cool[:, 2] > cool[:, 0]).all()
    # deeper colour (darker) with |level|
    assert (np.diff(warm.sum(axis=1)) < 0).all() and (np.diff(cool.sum(axis=1)) < 0).all()


def test_meshes_are_well_formed():
    for t in (discrete(), surface_a(12, 9, start=(0, 0), goal=(8, 11))):
        mesh = terrain_mesh(t)
        assert mesh.triangles.max() < len(mesh.positions)
        assert len(mesh.colours) == len(mesh.normals) == len(mesh.positions)
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, rtol=1e-5)
        p = path_3d([t.start, t.goal], mesh)
        assert p.shape == (2, 3) and (p[:, :2] == np.array([t.start, t.goal]) + 0.5).all()
    # plateau map: one flat top per cell at its level; the view's frame has z down (z = -level)
    levels = np.array([[0, 1], [2, 0]])
    tops = blocky_mesh(levels).positions[: 4 * levels.size].reshape(levels.size, 4, 3)
    assert (tops[:, :, 2] == levels.reshape(-1, 1)).all()
    t = discrete()
    view_tops = terrain_mesh(t).positions[: 4 * t.levels.size].reshape(t.levels.size, 4, 3)
    assert (view_tops[:, :, 2] == -t.levels.reshape(-1, 1)).all()


SIGNAL_SCRIPT = r"""
import os, signal, sys, time, pathlib
from hopper_rl.record import make_recorder
rec = make_recorder({"mode": "save", "flush_every": 1000}, pathlib.Path(sys.argv[1]), "sig")
rec.log_episodes([{"episode": i, "frames": i, "steps": 1, "return": 0.0, "success": 1, "epsilon": 0.1,
                   "loss": 0.0, "qtarget": 0.0} for i in range(25)])  # buffered: below flush_every
if sys.argv[2] == "exit":    # the usual handler: turn SIGTERM into SystemExit; atexit closes
    signal.signal(signal.SIGTERM, lambda s, f: sys.exit(128 + s))
else:                        # close from inside the handler, then leave at once
    def handler(s, f):
        rec.close()
        os._exit(128 + s)
    signal.signal(signal.SIGTERM, handler)
os.kill(os.getpid(), signal.SIGTERM)
time.sleep(30)
"""


@pytest.mark.parametrize("how", ["exit", "close"])
def test_sigterm_still_finishes_the_file(tmp_path, how):
    res = subprocess.run([sys.executable, "-c", SIGNAL_SCRIPT, str(tmp_path), how], capture_output=True,
                         text=True, timeout=60, cwd=pathlib.Path(__file__).resolve().parents[1])
    assert res.returncode == 143, res.stderr
    verify(tmp_path / "recording.rrd")
    assert readback.row_counts(tmp_path / "recording.rrd")["/metrics/steps"] == 25
