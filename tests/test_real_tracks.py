"""Articulation estimation on the real tracks of Sturm et al. (PR2 kitchen runs, marker tracks): what can be checked."""

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from artisg.articulation import estimate_articulation, load_track

# The data lies in shared/ beside the checkout (as in CI); ARTISG_REAL_TRACKS overrides.
_CANDIDATES = [Path(os.environ["ARTISG_REAL_TRACKS"])] if "ARTISG_REAL_TRACKS" in os.environ else [
    Path(__file__).resolve().parents[2] / "shared" / "data" / "real-tracks",
    Path("/work/shared/data/real-tracks"),
]
DATA = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
PR2 = DATA / "mechanisms_iros_2010"
if not PR2.is_dir() and os.environ.get("CI"):
    raise RuntimeError(f"real tracks not found at {DATA}: CI must run these tests")
pytestmark = pytest.mark.skipif(not PR2.is_dir(), reason=f"real tracks not found at {DATA} (set ARTISG_REAL_TRACKS)")

# The README's bound on the door axes is 8 deg; the estimator's worst run is 3.05 deg
# (left_door/004, whose gripper slid 2.5 cm up the handle), so these tolerances are what
# it holds to, with margin. Measured figures: docs/articulation.md.
DOOR_VERTICAL_TOL = np.radians(4.0)  # [rad], angle of the axis to +z, sign-free
DISHWASHER_HORIZONTAL_TOL = np.radians(2.5)  # [rad], angle of the axis to the floor (worst 1.83 deg)
# Runs in one folder open the same mechanism: the handle's radius about the hinge and the
# drawer's travel agree across runs within these.
RADIUS_SPREAD_TOL = 0.05  # [m]
TRAVEL_SPREAD_TOL = 0.02  # [m] (measured spread 1.3 cm)


def _runs(folder):
    return sorted((PR2 / folder).glob("*.log")) if PR2.is_dir() else []


ALL_TRACKS = sorted(PR2.glob("*/*.log")) + [DATA / "door.txt", DATA / "drawer.txt"] if PR2.is_dir() else []


@pytest.mark.parametrize("path", ALL_TRACKS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_real_track_loads_as_numpy_reads_it(path):
    """The strict track reader (plain decimal numbers only, bounded coordinates and size) takes every real
    track, and reads the same numbers as np.loadtxt, the reference; the tracks are far inside the limits."""
    from artisg.articulation import track_file

    P, Q = load_track(path)
    ref = np.loadtxt(path)
    assert np.array_equal(P, ref[:, :3]) and np.all(np.isfinite(P))
    assert (Q is None) == (ref.shape[1] < 7)
    if Q is not None:
        assert np.allclose(Q, ref[:, 3:7] / np.linalg.norm(ref[:, 3:7], axis=1, keepdims=True), rtol=0, atol=1e-12)
    assert np.abs(P).max() < track_file.MAX_COORDINATE / 100
    assert path.stat().st_size < track_file.MAX_TRACK_BYTES / 100


def _estimate(path):
    positions, quaternions = load_track(path)
    return estimate_articulation(positions, quaternions)


def _angle_to_z(direction):
    return float(np.arccos(min(1.0, abs(direction[2]))))


@pytest.mark.parametrize("path", _runs("left_door") + _runs("right_door"), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_doors_are_revolute_about_a_vertical_axis(path):
    est = _estimate(path)
    assert est.type == "revolute"
    assert _angle_to_z(est.axis_direction) < DOOR_VERTICAL_TOL
    assert np.radians(60) < est.range < np.radians(110)


@pytest.mark.parametrize("path", _runs("dishwasher"), ids=lambda p: f"dishwasher/{p.stem}")
def test_dishwasher_is_revolute_about_a_horizontal_axis(path):
    est = _estimate(path)
    assert est.type == "revolute"
    assert abs(np.pi / 2 - _angle_to_z(est.axis_direction)) < DISHWASHER_HORIZONTAL_TOL


@pytest.mark.parametrize("path", _runs("drawer"), ids=lambda p: f"drawer/{p.stem}")
def test_drawers_are_prismatic(path):
    est = _estimate(path)
    assert est.type == "prismatic"
    assert _angle_to_z(est.axis_direction) > np.radians(85)  # a drawer slides level


@pytest.mark.parametrize("folder", ["left_door", "right_door", "dishwasher"])
def test_runs_of_one_mechanism_agree_on_the_radius(folder):
    radii = [_estimate(p).radius for p in _runs(folder)]
    assert np.ptp(radii) < RADIUS_SPREAD_TOL


def test_runs_of_the_drawer_agree_on_its_travel():
    travel = [_estimate(p).range for p in _runs("drawer")]
    assert np.ptp(travel) < TRAVEL_SPREAD_TOL


def test_door_marker_track_is_revolute_by_its_orientations():
    """413 poses, ~1 cm position noise: the 70 deg the marker turns decide it.

    From the positions alone a line fits the 15 cm of travel about as well as an arc
    (honest: the BIC then prefers the simpler line), so this checks both.
    """
    positions, quaternions = load_track(DATA / "door.txt")
    six = estimate_articulation(positions, quaternions)
    assert six.type == "revolute" and six.used_quaternions
    assert six.swept_angle > np.radians(60)
    assert estimate_articulation(positions).type == "prismatic"


def test_drawer_marker_track_is_prismatic():
    """19 poses, ~1 cm noise, an orientation that wanders by +-8 deg (not with the opening).

    Prismatic with and without the orientations; with them the margin is modest (the BIC
    of the rigid revolute motion is ~12 higher), because the rotation model explains the
    wandering orientation but not the 27 cm travel.
    """
    positions, quaternions = load_track(DATA / "drawer.txt")
    for q in (quaternions, None):
        est = estimate_articulation(positions, q)
        assert est.type == "prismatic"
        assert est.bic["prismatic"] < est.bic["revolute"]
        assert est.range == pytest.approx(0.27, abs=0.01)


@pytest.mark.parametrize("path", _runs("dishwasher"), ids=lambda p: f"dishwasher/{p.stem}")
def test_a_naive_circle_fit_from_a_poor_guess_fails_on_the_dishwasher(path):
    """The paper's SVD plane and least squares from a guess 0.3 m on the convex side of the
    arc run off to a straight line (radius > 100 m); the estimator finds the 0.65 m front."""
    P, _ = load_track(path)
    m = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - m)
    xy = np.stack([(P - m) @ vt[0], (P - m) @ vt[1]], axis=1)
    est = estimate_articulation(P)
    centre = np.array([(est.axis_point - m) @ vt[0], (est.axis_point - m) @ vt[1]])
    guess = -0.3 * centre / np.linalg.norm(centre)
    naive = least_squares(lambda x: np.hypot(xy[:, 0] - x[0], xy[:, 1] - x[1]) - x[2], np.r_[guess, 0.3])
    assert naive.x[2] > 100.0
    assert est.type == "revolute" and 0.6 < est.radius < 0.7
