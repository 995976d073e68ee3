"""Surface point tracking baseline (the paper's CoTracker row) on a short static-view drawer demo."""

import json

import numpy as np
import pytest

from artisg.baselines.surface_flow import SurfaceFlowError, estimate_from_surface_flow, track_surface_points
from artisg.demo.folder import load_demo
from artisg.sim.demonstrator import demonstrate
from artisg.sim.scene import build_scene
from artisg.sim.sensor_noise import SensorNoise

DRAWER = "drawer_0/handle_0"  # tabletop seed 0; its textured front faces the static camera
AXIS_TOL_DEG = 15.0  # a baseline: loose


@pytest.fixture(scope="module")
def drawer_demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("surface_flow")
    out = demonstrate(build_scene("tabletop", 0), root / "demo", element_id=DRAWER, view="static",
                      registration="shared", rng=np.random.default_rng(4), noise=SensorNoise.none(), fps=8,
                      open_duration_s=1.5, width=320, height=240, progress=False, truth_path=root / "truth.json")
    return load_demo(out), json.loads((root / "truth.json").read_text())


def test_tracks_cover_the_grasped_frames_and_some_move(drawer_demo):
    demo, _ = drawer_demo
    tracks = track_surface_points(demo, max_points=100, rng=np.random.default_rng(0))
    assert np.array_equal(tracks.frame_indices, np.flatnonzero(demo.grasped))
    assert tracks.pixels.shape[:2] == tracks.points_world.shape[:2] == (len(tracks.moving), len(tracks.frame_indices))
    assert len(tracks.moving) <= 100 and 3 <= tracks.moving.sum() < len(tracks.moving)


def test_drawer_estimate_matches_the_truth(drawer_demo):
    demo, truth = drawer_demo
    est = estimate_from_surface_flow(demo, rng=np.random.default_rng(0))
    assert est.type == truth["joint"]["type"] == "prismatic"
    cos = abs(float(np.dot(est.axis_direction, truth["joint"]["direction_world"])))
    assert np.degrees(np.arccos(min(1.0, cos))) < AXIS_TOL_DEG


def test_untextured_seed_region_raises(drawer_demo):
    demo, _ = drawer_demo
    with pytest.raises(SurfaceFlowError):
        track_surface_points(demo, seed_region_px=0.5, exclude_radius_px=0, rng=np.random.default_rng(0))
