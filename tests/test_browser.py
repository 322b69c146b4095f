"""End to end: a recording opens in the real Rerun web viewer (headless Chromium) and shows the map.

Opt-in (``pytest -m browser``): needs Debian's ``chromium`` (``apt-get install -y chromium``) and
the ``browser`` extra (``pip install -e '.[browser]'``: Playwright's Python package, no browser
download). Everything runs on 127.0.0.1; requests elsewhere are aborted.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pytest

pytestmark = pytest.mark.browser

HERE = pathlib.Path(__file__).resolve().parent


def _require_tools() -> None:
    # Failing (not skipping) is deliberate: this test runs only when asked for with -m browser,
    # and a silent skip would make "the browser check passed" mean nothing.
    from browser.viewer import CHROMIUM

    try:
        import playwright  # noqa: F401
    except ImportError:
        pytest.fail("the browser test needs Playwright: pip install -e '.[browser]'")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"the browser test needs Chromium at {CHROMIUM}: apt-get install -y chromium")


@pytest.fixture(scope="module")
def viewer_assets(tmp_path_factory) -> pathlib.Path:
    _require_tools()
    from browser.viewer import copy_viewer_assets

    return copy_viewer_assets(tmp_path_factory.mktemp("viewer_assets"))


def near(img: np.ndarray, colour, tol: int) -> np.ndarray:
    return (np.abs(img[..., :3].astype(np.int16) - np.asarray(colour, np.int16)) <= tol).all(axis=-1)


REAL_RUN = ["agent=tabular", "terrain=discrete", "terrain.perturb.percent=2"]


def test_recording_renders_in_web_viewer(tmp_path, viewer_assets):
    from browser.viewer import screenshot_rrd
    from conftest import run_module
    from helpers import compose_cfg
    from PIL import Image

    from hopper_rl.record.colours import SEA_LEVEL, level_colours
    from hopper_rl.record.rerun_recorder import METRICS
    from hopper_rl.terrain import make_terrain

    # a real training run, recorded as every run is
    run_dir = tmp_path / "run"
    r = run_module("hopper_rl.run", *REAL_RUN, f"hydra.run.dir={run_dir}", "progress=false")
    assert r.returncode == 0, r.stderr[-2000:]
    rrd = run_dir / "recording.rrd"
    png = tmp_path / "viewer.png"
    info = screenshot_rrd(rrd, png, viewer_assets)
    assert info["stable"], f"the viewer never settled: {info}"
    assert not info["errors"], info["errors"]

    img = np.asarray(Image.open(png).convert("RGB"))
    h, w, _ = img.shape
    # The 2-D map (30 x 30 cells, mostly sea level) fills a few hundred pixels square: a loading
    # or error page has none of its light green, and no warm plateau colours.
    terrain = make_terrain(compose_cfg(*REAL_RUN).terrain)
    warm_colours = np.unique(level_colours(terrain.levels)[terrain.levels > 0], axis=0)
    sea = int(near(img, SEA_LEVEL, 6).sum())
    warm = int(sum(near(img, c, 6).sum() for c in warm_colours))
    assert sea > 0.02 * h * w, f"only {sea} sea-level pixels in {png}"
    assert warm > 0.02 * h * w, f"only {warm} warm-colour pixels in {png}"
    # The plots render their series: the steps line's colour is on screen.
    assert near(img, METRICS["steps"][1], 20).sum() > 100, f"no steps plot in {png}"


# Two conditions (the two perturbed maps) x two seeds, agent=tabular, kept short.
SWEEP_RUN = ["agent=tabular", "+exp=perturb1pct,perturb4pct", "seed=0,1", "collector.total_frames=16384",
             "record.mode=off", "progress=false"]


def test_sweep_recording_renders_in_web_viewer(tmp_path, viewer_assets):
    """``python -m analysis.view`` on a real sweep: both level maps with the final greedy paths, and
    the overlaid metric plots in each condition's colour (docs/images/sweep_viewer.png is this
    view of a longer sweep, taken with ``python tests/browser/viewer.py``)."""
    from browser.viewer import screenshot_rrd
    from conftest import run_module
    from PIL import Image

    from analysis.view import PALETTE
    from hopper_rl.record.colours import SEA_LEVEL

    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *SWEEP_RUN, f"hydra.sweep.dir={d}")
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_module("analysis.view", str(d))
    assert r.returncode == 0, r.stderr[-2000:]
    png = tmp_path / "sweep.png"
    info = screenshot_rrd(d / "sweep.rrd", png, viewer_assets)
    assert info["stable"], f"the viewer never settled: {info}"
    assert not info["errors"], info["errors"]
    img = np.asarray(Image.open(png).convert("RGB"))
    h, w, _ = img.shape
    assert near(img, SEA_LEVEL, 6).sum() > 0.02 * h * w, f"no level map in {png}"
    for colour in PALETTE[:2]:  # the two conditions' lines (plots) and greedy paths (maps)
        assert near(img, colour, 20).sum() > 200, f"condition colour {colour} not on screen in {png}"
