"""Tests of the ArUco tracking sphere layout and of the UMI gripper model, up to a rendered PnP pose."""

from __future__ import annotations

import json

import numpy as np
import pytest

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2
import mujoco
from scipy.spatial.transform import Rotation

from artisg.errors import RobotModelError
from artisg.transforms import invert_transform, make_transform, quat_wxyz_from_xyzw
from robots.camera import T_world_cam_from_mujoco, intrinsics_from_mujoco
from robots.tracking_sphere import (
    ARUCO_DICTIONARIES,
    DEFAULT_DESIGN,
    DEFAULT_LAYOUT_PATH,
    MAX_LAYOUT_BYTES,
    MarkerLayout,
    MarkerLayoutError,
    SphereDesign,
    aruco_dictionary,
    SphereMarkerDetector,
    generate_layout,
    layout_to_dict,
    load_layout,
    marker_correspondences,
    rhombicuboctahedron_faces,
    save_layout,
)
from robots.umi import MAX_OPENING, T_SPHERE_TIP, UmiNames, attach_umi, umi_spec

GEOM_TOL = 1e-12  # [m] exact construction
ROUND_TRIP_TOL = 1e-15  # [m] JSON floats round-trip exactly; allow an ulp
POSE_TOL_M = 0.003  # brief: 3 mm
POSE_TOL_RAD = np.deg2rad(1.0)  # brief: 1 deg
MEDIAN_POSE_TOL_M = 0.001  # measured median 0.5 mm; a regression guard
MEDIAN_POSE_TOL_RAD = np.deg2rad(0.4)  # measured median 0.2 deg
GRASP_SLIP_TOL = 0.005  # [m] box left behind while lifting 10 cm
WIDTH, HEIGHT, FOVY_DEG = 640, 480, 45.0
CAMERA_DISTANCE = 0.6  # [m]
N_VIEWS = 10
# Views from below the gripper's waist are hidden by the handle; a head-mounted camera
# looks from above. Keep views whose sphere->camera direction has y >= this (sphere frame).
MIN_VIEW_UP = -0.25
MIN_MARKERS = 2


@pytest.fixture(scope="module")
def layout():
    return generate_layout()


def test_layout_has_26_unique_ids(layout):
    assert layout.ids.tolist() == list(range(26))
    assert layout.corners_sphere.shape == (26, 4, 3) and layout.normals_sphere.shape == (26, 3)
    assert layout.dictionary == "DICT_4X4_50"


def test_markers_are_planar_squares_on_their_faces(layout):
    faces = rhombicuboctahedron_faces(DEFAULT_DESIGN.edge_length)
    assert [f.kind for f in faces].count("square") == 18 and [f.kind for f in faces].count("triangle") == 8
    for k, face in enumerate(faces):
        c = layout.corners_sphere[k]
        n = layout.normals_sphere[k]
        np.testing.assert_allclose(n, face.normal_sphere, atol=GEOM_TOL)
        side = DEFAULT_DESIGN.square_marker_side if face.kind == "square" else DEFAULT_DESIGN.triangle_marker_side
        edges = np.roll(c, -1, axis=0) - c
        np.testing.assert_allclose(np.linalg.norm(edges, axis=1), side, atol=GEOM_TOL)
        np.testing.assert_allclose(edges[:, None, :] @ edges[(np.arange(4) + 1) % 4][:, :, None], 0, atol=GEOM_TOL)
        # on the face plane, inside the face with at least the design margin to every edge
        np.testing.assert_allclose((c - face.vertices_sphere[0]) @ n, 0.0, atol=GEOM_TOL)
        margin = DEFAULT_DESIGN.square_margin if face.kind == "square" else DEFAULT_DESIGN.triangle_margin
        v = face.vertices_sphere
        for a, b in zip(v, np.roll(v, -1, axis=0)):
            inward = np.cross(n, b - a)
            inward /= np.linalg.norm(inward)
            assert np.all((c - a) @ inward >= margin - GEOM_TOL)


def test_corner_order_turns_clockwise_about_outward_normal(layout):
    c = layout.corners_sphere
    turn = np.cross(c[:, 1] - c[:, 0], c[:, 3] - c[:, 0])
    assert np.all(np.einsum("ij,ij->i", turn, layout.normals_sphere) < 0)  # (c1-c0)x(c3-c0) points inwards
    assert np.all(np.einsum("ij,ij->i", c.mean(axis=1), layout.normals_sphere) > 0)  # normals point outwards


def test_stored_layout_equals_generated(layout):
    stored = load_layout(DEFAULT_LAYOUT_PATH)
    assert stored.dictionary == layout.dictionary
    np.testing.assert_array_equal(stored.ids, layout.ids)
    np.testing.assert_allclose(stored.corners_sphere, layout.corners_sphere, atol=ROUND_TRIP_TOL, rtol=0)
    np.testing.assert_allclose(stored.normals_sphere, layout.normals_sphere, atol=ROUND_TRIP_TOL, rtol=0)


def test_json_round_trip(layout, tmp_path):
    path = tmp_path / "layout.json"
    save_layout(layout, path)
    assert load_layout(path) == layout


def test_loader_names_the_file_and_the_problem(layout, tmp_path):
    with pytest.raises(MarkerLayoutError, match="missing.json.*not found"):
        load_layout(tmp_path / "missing.json")
    doc = layout_to_dict(layout)
    doc["markers"][5]["corners"] = doc["markers"][5]["corners"][::-1]  # mirrored corner order
    bad = tmp_path / "mirrored.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(MarkerLayoutError, match=r"mirrored\.json.*marker id 5.*wrong way"):
        load_layout(bad)
    doc = layout_to_dict(layout)
    doc["markers"][3]["id"] = 0
    bad.write_text(json.dumps(doc))
    with pytest.raises(MarkerLayoutError, match=r"duplicate marker ids \[0\]"):
        load_layout(bad)
    doc["dictionary"] = "DICT_4X4_51"
    bad.write_text(json.dumps(doc))
    with pytest.raises(MarkerLayoutError, match="unknown ArUco dictionary"):
        load_layout(bad)


def test_correspondences_ignore_unknown_and_duplicate_ids(layout):
    rng = np.random.default_rng(1)
    ids = np.array([[3], [40], [7], [7], [25]])
    corners = [rng.uniform(0, 640, (1, 4, 2)) for _ in ids]
    c = marker_correspondences(layout, ids, corners)
    assert c.marker_ids.tolist() == [3, 25]
    np.testing.assert_array_equal(c.object_points_sphere[:4], layout.corners_of(3))
    np.testing.assert_array_equal(c.image_points[4:], corners[4][0])
    empty = marker_correspondences(layout, None, ())
    assert len(empty) == 0 and empty.object_points_sphere.shape == (0, 3) and empty.image_points.shape == (0, 2)


def test_wrong_dictionary_and_wrong_id_markers_are_not_matched(layout):
    """A DICT_5X5_50 marker and a DICT_4X4_50 marker outside the layout yield no correspondence."""
    image = np.full((300, 900), 255, np.uint8)
    d4 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    d5 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50)
    image[60:240, 60:240] = cv2.aruco.generateImageMarker(d5, 3, 180)
    image[60:240, 360:540] = cv2.aruco.generateImageMarker(d4, 40, 180)
    image[60:240, 660:840] = cv2.aruco.generateImageMarker(d4, 3, 180)
    c = SphereMarkerDetector(layout).detect(image)
    assert c.marker_ids.tolist() == [3]
    # the AprilTag corners are shifted to pixel centres: the marker's top-left pixel centre is (660, 60)
    np.testing.assert_allclose(c.image_points[0], [659.5, 59.5], atol=0.05)


@pytest.fixture(scope="module")
def umi_scene():
    spec = umi_spec()
    spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], fovy=FOVY_DEG)
    # a checkered wall behind the sphere: clutter for the detector
    tex = spec.add_texture(name="wall", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                           width=256, height=256, rgb1=[0.55, 0.5, 0.45], rgb2=[0.3, 0.3, 0.32])
    mat = spec.add_material(name="wall", texrepeat=[8, 8])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1], pos=[0, 0, -1.2], material="wall")
    model = spec.compile()
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, HEIGHT, WIDTH)
    yield model, data, renderer
    renderer.close()


def _set_sphere_pose(model, data, T_world_sphere):
    names = UmiNames("umi")
    T_world_tip = T_world_sphere @ T_SPHERE_TIP
    adr = model.joint(names.free_joint).qposadr[0]
    data.qpos[adr : adr + 3] = T_world_tip[:3, 3]
    data.qpos[adr + 3 : adr + 7] = quat_wxyz_from_xyzw(Rotation.from_matrix(T_world_tip[:3, :3]).as_quat())
    mujoco.mj_forward(model, data)


def test_sphere_site_and_tip_site_match_T_SPHERE_TIP(umi_scene):
    model, data, _ = umi_scene
    rng = np.random.default_rng(2)
    T_world_sphere = make_transform(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-0.2, 0.2, 3))
    _set_sphere_pose(model, data, T_world_sphere)
    names = UmiNames("umi")
    pose = {s: make_transform(data.site(s).xmat.reshape(3, 3), data.site(s).xpos) for s in (names.tip_site, names.sphere_site)}
    np.testing.assert_allclose(invert_transform(pose[names.sphere_site]) @ pose[names.tip_site], T_SPHERE_TIP, atol=1e-9)
    np.testing.assert_allclose(pose[names.sphere_site], T_world_sphere, atol=1e-9)


def test_rendered_sphere_pose_from_pnp(umi_scene, layout):
    """Render 10 seeded views at 0.6 m; SQPNP + LM on all visible corners recovers the sphere pose."""
    model, data, renderer = umi_scene
    mujoco.mj_forward(model, data)
    T_world_cam = T_world_cam_from_mujoco(data, "cam")
    K = intrinsics_from_mujoco(model, "cam", WIDTH, HEIGHT).K
    detector = SphereMarkerDetector(layout, refinement="apriltag")
    rng = np.random.default_rng(0)
    errors = []
    while len(errors) < N_VIEWS:
        R_cam_sphere = Rotation.random(random_state=rng).as_matrix()
        if (R_cam_sphere.T @ [0.0, 0.0, -1.0])[1] < MIN_VIEW_UP:
            continue
        T_cam_sphere = make_transform(R_cam_sphere, [*rng.uniform(-0.08, 0.08, 2), CAMERA_DISTANCE])
        _set_sphere_pose(model, data, T_world_cam @ T_cam_sphere)
        renderer.update_scene(data, "cam")
        corr = detector.detect(renderer.render())
        assert len(corr) >= MIN_MARKERS, f"view {len(errors)}: only markers {corr.marker_ids.tolist()} found"
        ok, rvec, tvec = cv2.solvePnP(corr.object_points_sphere, corr.image_points, K, None, flags=cv2.SOLVEPNP_SQPNP)
        assert ok
        rvec, tvec = cv2.solvePnPRefineLM(corr.object_points_sphere, corr.image_points, K, None, rvec, tvec)
        # evaluator: the true pose comes from the simulator
        site = data.site(UmiNames("umi").sphere_site)
        T_cam_sphere_true = invert_transform(T_world_cam) @ make_transform(site.xmat.reshape(3, 3), site.xpos)
        dt = np.linalg.norm(tvec.ravel() - T_cam_sphere_true[:3, 3])
        dR = cv2.Rodrigues(rvec)[0].T @ T_cam_sphere_true[:3, :3]
        errors.append((dt, np.linalg.norm(Rotation.from_matrix(dR).as_rotvec()), len(corr)))
    e = np.array(errors)
    print(
        f"\nsphere pose over {N_VIEWS} views: median {1e3 * np.median(e[:, 0]):.2f} mm / "
        f"{np.rad2deg(np.median(e[:, 1])):.3f} deg, max {1e3 * e[:, 0].max():.2f} mm / "
        f"{np.rad2deg(e[:, 1].max()):.3f} deg, markers per view {e[:, 2].min():.0f}-{e[:, 2].max():.0f}"
    )
    assert np.all(e[:, 0] < POSE_TOL_M) and np.all(e[:, 1] < POSE_TOL_RAD)
    assert np.median(e[:, 0]) < MEDIAN_POSE_TOL_M and np.median(e[:, 1]) < MEDIAN_POSE_TOL_RAD


def test_fingers_grasp_and_lift_a_box():
    """The hand (mocap) closes the fingers on a 3 cm box on a table and lifts it 10 cm."""
    spec = umi_spec(mocap=True)
    names = UmiNames("umi")
    down = [0.0, 1.0, 0.0, 0.0]  # wxyz: tip z (approach) points down
    spec.body(names.body).quat = down
    spec.body(names.hand_body).quat = down
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.2, 0.2, 0.01], pos=[0, 0, -0.05])
    box = spec.worldbody.add_body(name="box")
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.015, 0.015, 0.04], mass=0.1)
    model = spec.compile()
    data = mujoco.MjData(model)
    act = model.actuator(names.actuator).id
    np.testing.assert_allclose(model.actuator_ctrlrange[act], [0.0, MAX_OPENING])
    data.ctrl[act] = 0.06
    for _ in range(300):
        mujoco.mj_step(model, data)
    q = [data.joint(j).qpos[0] for j in names.finger_joints]
    np.testing.assert_allclose(q, [0.03, 0.03], atol=1e-4)  # symmetric, at the commanded opening
    data.ctrl[act] = 0.0
    for k in range(1500):
        data.mocap_pos[0, 2] = min(0.1, 2e-4 * k)
        mujoco.mj_step(model, data)
    assert data.body("box").xpos[2] > 0.1 - GRASP_SLIP_TOL


def test_bad_inputs_raise():
    with pytest.raises(RobotModelError, match="unknown ArUco dictionary 'DICT_9X9'"):
        SphereDesign(dictionary="DICT_9X9")
    with pytest.raises(RobotModelError, match="first_id"):
        SphereDesign(first_id=30)
    with pytest.raises(RobotModelError, match="already has a body named 'umi'"):
        attach_umi(umi_spec())


# ------------------------------------------------------------------ layout file: every bad input is a MarkerLayoutError

SHIPPED_TEXT = DEFAULT_LAYOUT_PATH.read_text()


def _write(tmp_path, doc_or_text, name="bad.json"):
    path = tmp_path / name
    path.write_text(doc_or_text if isinstance(doc_or_text, str) else json.dumps(doc_or_text))
    return path


def _shipped() -> dict:
    return json.loads(SHIPPED_TEXT)


def test_aruco_dictionary_refuses_non_strings_and_lists_the_valid_names(tmp_path):
    for name in (5, None, b"DICT_4X4_50", ["DICT_4X4_50"], "DICT_", "dict_4x4_50"):
        with pytest.raises(RobotModelError, match="unknown ArUco dictionary.*choose one of .*DICT_4X4_50"):
            aruco_dictionary(name)
    assert set(ARUCO_DICTIONARIES) >= {"DICT_4X4_50", "DICT_ARUCO_ORIGINAL"}
    doc = _shipped()
    doc["dictionary"] = 5
    with pytest.raises(MarkerLayoutError, match=r"bad\.json: dictionary: unknown ArUco dictionary 5"):
        load_layout(_write(tmp_path, doc))


def test_deeply_nested_json_is_refused(tmp_path):
    with pytest.raises(MarkerLayoutError, match="nested deeper than"):
        load_layout(_write(tmp_path, "[" * 100_000 + "]" * 100_000))
    with pytest.raises(MarkerLayoutError, match="nested deeper than"):
        load_layout(_write(tmp_path, SHIPPED_TEXT.replace('"units"', '"x": ' + "[" * 50_000 + "]" * 50_000 + ', "units"')))


def test_over_long_integers_are_refused(tmp_path):
    text = SHIPPED_TEXT.replace('"id": 3,', '"id": 3' + "0" * 5000 + ",")
    with pytest.raises(MarkerLayoutError, match="integer of 5001 digits"):
        load_layout(_write(tmp_path, text))


def test_huge_numbers_are_refused_naming_the_field(tmp_path):
    for huge in (10**400, 1e300, -5.0):
        doc = _shipped()
        doc["markers"][2]["corners"][1][0] = huge
        with pytest.raises(MarkerLayoutError, match=r"marker id 2: corners/normal: corners\[1\]\[0\] must be a finite "
                                                    r"number in \[-1.0, 1.0\]"):
            load_layout(_write(tmp_path, doc))


def test_strings_are_not_numbers(tmp_path):
    for where in ("corners", "normal"):
        doc = _shipped()
        cell = doc["markers"][0][where]
        if where == "corners":
            cell[0][0] = str(cell[0][0])
        else:
            cell[0] = str(cell[0])
        with pytest.raises(MarkerLayoutError, match=rf"marker id 0: corners/normal: {where}\[0\].* must be a number, got '"):
            load_layout(_write(tmp_path, doc))
    doc = _shipped()
    doc["markers"][4]["id"] = "4"
    with pytest.raises(MarkerLayoutError, match=r"marker #4: id '4' is not an integer"):
        load_layout(_write(tmp_path, doc))


def test_bools_are_not_numbers(tmp_path):
    doc = _shipped()
    doc["markers"][0]["normal"] = [True, False, False]  # json: [true, false, false] == [1.0, 0.0, 0.0] to numpy
    with pytest.raises(MarkerLayoutError, match=r"normal\[0\] must be a number, got True"):
        load_layout(_write(tmp_path, doc))
    doc = _shipped()
    doc["version"] = True  # True == 1
    with pytest.raises(MarkerLayoutError, match="layout version True is not supported"):
        load_layout(_write(tmp_path, doc))


def test_nan_and_infinity_are_refused_anywhere(tmp_path):
    for token in ("NaN", "Infinity", "-Infinity"):
        text = SHIPPED_TEXT.replace('"frame": "sphere (origin at the polyhedron centre)"', f'"frame": {token}')
        with pytest.raises(MarkerLayoutError, match=f"{token} is not allowed"):
            load_layout(_write(tmp_path, text))


def test_a_non_regular_file_is_refused_without_blocking(tmp_path):
    import os
    import threading

    fifo = tmp_path / "layout.fifo"
    os.mkfifo(fifo)

    def writer():  # the old loader blocked on the open until a writer came, then read whatever it sent
        try:
            with open(fifo, "w") as f:
                f.write(SHIPPED_TEXT)
        except OSError:
            pass

    thread = threading.Thread(target=writer, daemon=True)
    thread.start()
    try:
        with pytest.raises(MarkerLayoutError, match=r"layout\.fifo: not a regular file"):
            load_layout(fifo)
        with pytest.raises(MarkerLayoutError, match="not a regular file"):
            load_layout(tmp_path)
    finally:
        fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # lets the writer's open return
        thread.join(timeout=5)
        os.close(fd)
    link = tmp_path / "link.json"
    link.symlink_to(DEFAULT_LAYOUT_PATH)  # the given path may be a symlink to a regular file
    assert load_layout(link) == load_layout(DEFAULT_LAYOUT_PATH)


def test_an_oversized_file_is_refused(tmp_path):
    path = _write(tmp_path, SHIPPED_TEXT + " " * MAX_LAYOUT_BYTES)  # valid JSON, padded past the cap
    with pytest.raises(MarkerLayoutError, match=f"a layout has at most {MAX_LAYOUT_BYTES}"):
        load_layout(path)


def test_bad_paths_are_layout_errors(tmp_path):
    with pytest.raises(MarkerLayoutError, match="cannot open"):
        load_layout(str(tmp_path / "a\0b.json"))
    with pytest.raises(MarkerLayoutError, match="must be a str or os.PathLike"):
        load_layout(5)


def test_duplicate_keys_are_refused(tmp_path):
    text = SHIPPED_TEXT.replace('"units": "m"', '"units": "mm", "units": "m"')
    with pytest.raises(MarkerLayoutError, match="duplicate key 'units'"):
        load_layout(_write(tmp_path, text))
    text = SHIPPED_TEXT.replace('{"id": 7,', '{"id": 99, "id": 7,')
    with pytest.raises(MarkerLayoutError, match="duplicate key 'id'"):
        load_layout(_write(tmp_path, text))


def test_unknown_keys_are_refused_listing_the_allowed_ones(tmp_path):
    doc = _shipped()
    doc["colour"] = "red"
    with pytest.raises(MarkerLayoutError, match="layout: unknown key 'colour'; allowed: format, version, frame, units"):
        load_layout(_write(tmp_path, doc))
    doc = _shipped()
    doc["markers"][3]["side"] = 0.03
    with pytest.raises(MarkerLayoutError, match=r"markers\[3\]: unknown key 'side'; allowed: id, corners, normal"):
        load_layout(_write(tmp_path, doc))
    doc = _shipped()
    del doc["units"]
    with pytest.raises(MarkerLayoutError, match="layout: missing key 'units'"):
        load_layout(_write(tmp_path, doc))
    doc = _shipped()
    del doc["frame"]  # a note only: optional
    assert load_layout(_write(tmp_path, doc)) == load_layout(DEFAULT_LAYOUT_PATH)


def test_header_fields_are_typed(tmp_path):
    for key, value, match in (("version", 1.0, "layout version 1.0 is not supported"),
                              ("frame", {"origin": "centre"}, "frame must be a note"),
                              ("frame", "x" * 1000, "frame must be a note"),
                              ("units", ["m"], "units must be 'm'"),
                              ("format", None, "not a marker layout")):
        doc = _shipped()
        doc[key] = value
        with pytest.raises(MarkerLayoutError, match=match):
            load_layout(_write(tmp_path, doc))


def test_wrong_shapes_name_the_field(tmp_path):
    cases = (
        (lambda m: m["corners"].pop(), r"corners must be a list of 4 corners"),
        (lambda m: m["corners"][2].pop(), r"corners\[2\] must be a list of 3 numbers, got \["),
        (lambda m: m["corners"][1].__setitem__(2, [0.0]), r"corners\[1\]\[2\] must be a number, got \[0.0\]"),
        (lambda m: m.__setitem__("normal", [1.0, 0.0, 0.0, 0.0]), r"normal must be a list of 3 numbers"),
        (lambda m: m.__setitem__("normal", {"x": 1.0}), r"normal must be a list of 3 numbers, got \{'x': 1.0\}"),
    )
    for change, match in cases:
        doc = _shipped()
        change(doc["markers"][0])
        with pytest.raises(MarkerLayoutError, match=r"marker id 0: corners/normal: " + match):
            load_layout(_write(tmp_path, doc))
    doc = _shipped()
    doc["markers"] = {"0": doc["markers"][0]}
    with pytest.raises(MarkerLayoutError, match="markers must be a list of 1 to 50 markers"):
        load_layout(_write(tmp_path, doc))


def test_more_markers_than_the_dictionary_holds_are_refused_before_any_check(tmp_path):
    doc = _shipped()
    doc["markers"] = doc["markers"] * 2  # 52 > 50; ids repeat, but the count check comes first and is O(1)
    with pytest.raises(MarkerLayoutError, match=r"markers must be a list of 1 to 50 markers \(the size of DICT_4X4_50\), "
                                                r"got a list of 52 items"):
        load_layout(_write(tmp_path, doc))


def test_degenerate_marker_geometry_is_refused(tmp_path):
    c = _shipped()["markers"][0]["corners"]
    mid_point = list(np.mean(c, axis=0))
    off_plane = [c[0], c[1], c[2], [c[3][0] + 0.01, c[3][1], c[3][2]]]  # 1 cm off a 3 cm marker's plane
    cases = (
        ({"corners": [c[0], c[1], c[3], c[2]]}, "corner .* is no square corner"),  # self-intersecting order
        ({"corners": [c[0]] * 4}, "corners 0 and 1 are 0 m apart"),
        ({"corners": [c[0], c[1], mid_point, c[3]]}, "corner 2 is no square corner"),
        ({"corners": off_plane}, "off the marker's plane|deg off its corners' plane"),
        ({"normal": [0.7071067811865476, 0.7071067811865476, 0.0]}, r"normal \[0.707.* is 45.0 deg off its corners' plane"),
        ({"normal": [0.0, 0.0, 0.0]}, r"normal \[0.0, 0.0, 0.0\] has length 0"),
        ({"normal": [0.9, 0.0, 0.0]}, r"normal \[0.9, 0.0, 0.0\] has length 0.9, not 1"),
    )
    for change, match in cases:
        doc = _shipped()
        doc["markers"][0].update(change)
        with pytest.raises(MarkerLayoutError, match="marker id 0: " + match):
            load_layout(_write(tmp_path, doc))


def test_save_layout_refuses_what_load_layout_refuses(layout, tmp_path):
    bad = MarkerLayout(layout.dictionary, layout.ids, layout.corners_sphere * 1000.0, layout.normals_sphere)  # mm
    path = tmp_path / "mm.json"
    with pytest.raises(MarkerLayoutError, match=r"mm\.json: refusing to write .*must be a finite number in"):
        save_layout(bad, path)
    assert not path.exists()
    corners = layout.corners_sphere.copy()
    corners[0, 0, 0] = np.nan
    with pytest.raises(MarkerLayoutError, match="refusing to write"):
        save_layout(MarkerLayout(layout.dictionary, layout.ids, corners, layout.normals_sphere), path)
    assert not path.exists()


def test_saved_calibrated_layouts_load_back_equal(layout, tmp_path):
    rng = np.random.default_rng(7)
    for first_id, dictionary in ((0, "DICT_4X4_50"), (200, "DICT_6X6_250")):
        design = SphereDesign(dictionary=dictionary, first_id=first_id, edge_length=0.03)
        nominal = generate_layout(design)
        calibrated = MarkerLayout(dictionary, nominal.ids, nominal.corners_sphere + rng.normal(0, 2e-4, (26, 4, 3)),
                                  nominal.normals_sphere)
        path = tmp_path / f"{dictionary}.json"
        save_layout(calibrated, path)
        assert load_layout(path) == calibrated
