"""Scene-graph build (objects, top-k frames, elements) on small seeded simulated scans, checked against ground truth."""

import argparse
import json

import numpy as np
import pytest

import artisg  # noqa: F401  (MUJOCO_GL before mujoco)
from artisg.cli import build_cmd
from artisg.errors import InputError
from artisg.eval.graph_eval import evaluate_graph, truth_points
from artisg.graph.builder import build_graph
from artisg.graph.clustering import NOISE, dbscan
from artisg.graph.element_detector import DepthRegionDetector
from artisg.graph.frame_selection import select_views, FrameView
from artisg.graph.fusion import VoxelFuser
from artisg.graph.segmenter import GeometricSegmenter, LabelReadingSegmenter
from artisg.memory import load_graph
from artisg.scan import ScanWriter, load_scan
from artisg.scan.folder import ScanError
from artisg.sim.scanner import scan_scene
from artisg.sim.scene import build_object_scene, build_scene
from robots.camera import PinholeIntrinsics

N_FRAMES = 18  # frames per test scan (640x480); the build sees each object from a few passes
MIN_OBJECT_RECALL_GEOMETRIC = 0.75  # tabletop: four small objects; the table itself is cut away with its top
MIN_SEEN_FRACTION = 0.5  # a top-k frame shows at least this share of the object's best pixel count
MIN_KNOBS_FOUND = 3  # of the stove's 4 knobs
CABINET_BAR_HANDLE_SEED = 4  # build_object_scene("cabinet", 4) has a vertical bar handle


def _scan(tmp_path_factory, name, scene, seed, n_frames=N_FRAMES, with_instances=True):
    out = tmp_path_factory.mktemp(name) / "scan"
    scan_scene(scene, out, n_frames=n_frames, rng=np.random.default_rng(seed), progress=False,
               with_instances=with_instances)
    return load_scan(out)


@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    scene = build_scene("tabletop", 0)
    scan = _scan(tmp_path_factory, "tabletop", scene, 0)
    return scene, scan, truth_points(scene, scan)


@pytest.fixture(scope="module")
def tabletop_graph(tabletop):
    return build_graph(tabletop[1], segmenter=LabelReadingSegmenter(), progress=False)


# ---------------------------------------------------------------------------------------- objects and frames
def test_label_segmenter_gives_one_node_per_object_with_its_label(tabletop, tabletop_graph):
    scene, scan, truth = tabletop
    seen = sorted(truth.object_labels[o] for o, p in truth.objects.items() if len(p))
    assert sorted(o.label for o in tabletop_graph.objects.values()) == seen
    ev = evaluate_graph(tabletop_graph, truth)
    assert ev.object_recall == 1.0 and ev.object_precision == 1.0 and ev.object_label_accuracy == 1.0
    meta = tabletop_graph.meta
    assert meta["builder"]["segmenter"] == "labels" and set(meta["timing_s"]) >= {"fuse", "segment", "detect"}


def test_geometric_segmenter_finds_the_objects(tabletop):
    scene, scan, truth = tabletop
    graph = build_graph(scan, segmenter=GeometricSegmenter(), progress=False)
    assert {o.label for o in graph.objects.values()} == {"object"}
    small = [o for o in truth.objects if not o.startswith("table")]
    ev = evaluate_graph(graph, truth)
    assert ev.n_matched_objects >= MIN_OBJECT_RECALL_GEOMETRIC * len(small)


def test_topk_frames_see_the_object(tabletop, tabletop_graph):
    scene, scan, truth = tabletop
    ids = {label: i for i, label in scan.instance_labels.items()}
    counts = {label: np.array([(f.instances() == i).sum() for f in scan.frames]) for label, i in ids.items()}
    for oid, frames in tabletop_graph.meta["selected_frames"].items():
        pixels = counts[tabletop_graph.objects[oid].label]
        assert len(frames) == 5 and len(set(frames)) == 5
        assert all(pixels[t] >= MIN_SEEN_FRACTION * pixels.max() for t in frames), (oid, frames, pixels)


def test_random_selection_is_seeded_and_differs_from_topk(tabletop, tabletop_graph):
    scan = tabletop[1]
    a = build_graph(scan, selection="random", rng=np.random.default_rng(3), progress=False)
    b = build_graph(scan, selection="random", rng=np.random.default_rng(3), progress=False)
    assert a.meta["selected_frames"] == b.meta["selected_frames"]
    assert a.meta["selected_frames"] != tabletop_graph.meta["selected_frames"]
    with pytest.raises(InputError, match="rng"):
        build_graph(scan, selection="random", progress=False)
    with pytest.raises(InputError, match="topk, random"):
        build_graph(scan, selection="best", progress=False)


def test_select_views_topk_keeps_separated_best_frames():
    views = [FrameView(t, s, (0, 0, 1, 1)) for t, s in enumerate([0.1, 0.9, 0.85, 0.0, 0.5, 0.7])]
    positions = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.05, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0]])
    assert [v.frame for v in select_views(views, 3)] == [1, 2, 5]
    assert [v.frame for v in select_views(views, 3, camera_positions=positions, min_separation_m=0.2)] == [1, 5, 4]
    picked = select_views(views, 3, "random", np.random.default_rng(0))
    assert all(v.score > 0 for v in picked) and len(picked) == 3


class _MeanColourEncoder:
    """A stand-in image encoder: the mean RGB of a crop (3-D features)."""

    name = "mean-colour"

    def encode_images(self, images_rgb):
        return np.array([img.reshape(-1, 3).mean(axis=0) for img in images_rgb])


def test_encoder_features_are_contribution_weighted_crop_features(tabletop):
    graph = build_graph(tabletop[1], encoder=_MeanColourEncoder(), k=2, progress=False)
    assert graph.feature_dim == 3
    nodes = [*graph.objects.values(), *graph.elements.values()]
    assert all(n.feature.shape == (3,) and np.all((n.feature >= 0) & (n.feature <= 255)) for n in nodes)


# ---------------------------------------------------------------------------------------- elements
def test_bar_handle_found_on_a_cabinet_with_its_parent_edge(tmp_path_factory):
    scene = build_object_scene("cabinet", CABINET_BAR_HANDLE_SEED)
    assert [e.detail for e in scene.truth.elements] == ["bar handle"]
    scan = _scan(tmp_path_factory, "cabinet", scene, 1, n_frames=14)
    graph = build_graph(scan, progress=False)
    ev = evaluate_graph(graph, truth_points(scene, scan))
    assert [(e.label, e.parent_id) for e in graph.elements.values()] == [("handle", "cabinet_0")]
    assert ev.element_recall == 1.0 and ev.element_precision == 1.0 and ev.element_parent_accuracy == 1.0


def test_stove_knobs_and_handle_found_with_their_parent_edge(tmp_path_factory):
    scene = build_object_scene("stove", 0)
    scan = _scan(tmp_path_factory, "stove", scene, 2, n_frames=14)
    graph = build_graph(scan, progress=False)
    ev = evaluate_graph(graph, truth_points(scene, scan))
    labels = [e.label for e in graph.elements.values()]
    assert labels.count("knob") >= MIN_KNOBS_FOUND and labels.count("handle") == 1
    assert graph.edges == [(e.id, "stove_0") for e in graph.elements.values()]
    assert ev.element_precision == 1.0 and ev.element_label_accuracy == 1.0


PLAIN_BOX_XML = """<mujoco model="plain_box">
  <visual><headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5"/></visual>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.7 0.7 0.65 1"/>
    <body name="box" pos="0 0 0.4"><geom name="box" type="box" size="0.3 0.25 0.4" rgba="0.6 0.45 0.3 1"/></body>
  </worldbody>
</mujoco>
"""


def test_no_element_on_a_plain_box(tmp_path_factory):
    folder = tmp_path_factory.mktemp("box")
    (folder / "box.xml").write_text(PLAIN_BOX_XML)
    (folder / "box.artisg.json").write_text(json.dumps({"version": 1, "objects": [{"id": "box_0", "body": "box",
                                                                                    "label": "box"}]}))
    scene = build_scene(str(folder / "box.xml"))
    scan = _scan(tmp_path_factory, "box_scan", scene, 3, n_frames=12)
    for segmenter in (LabelReadingSegmenter(), GeometricSegmenter()):
        graph = build_graph(scan, segmenter=segmenter, progress=False)
        assert len(graph.objects) == 1 and len(graph.elements) == 0, segmenter.name


def test_depth_region_detector_on_a_synthetic_crop():
    """A fronto-parallel panel at 1 m with a bar 5 cm proud, a disk 2.5 cm proud and a square 4 mm proud."""
    K = PinholeIntrinsics(320, 240, 433.0, 433.0, 159.5, 119.5)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy  # metric offsets at 1 m
    depth = np.full((K.height, K.width), 1.0)
    depth[(np.abs(x + 0.1) < 0.0075) & (np.abs(y) < 0.1)] -= 0.05
    depth[np.hypot(x - 0.05, y + 0.05) < 0.015] -= 0.025
    depth[(np.abs(x - 0.1) < 0.015) & (np.abs(y - 0.12) < 0.015)] -= 0.004
    depth += np.random.default_rng(0).normal(0.0, 0.001, depth.shape)
    found = DepthRegionDetector().detect(np.zeros((K.height, K.width, 3), np.uint8), depth.astype(np.float32),
                                         ("handle", "knob", "button"), K)
    got = sorted((m.label, round(float(x[m.mask].mean()), 2), round(float(y[m.mask].mean()), 2)) for m in found)
    assert got == [("button", 0.1, 0.12), ("handle", -0.1, 0.0), ("knob", 0.05, -0.05)]
    only_knobs = DepthRegionDetector().detect(np.zeros((K.height, K.width, 3), np.uint8), depth.astype(np.float32),
                                              ("knob",), K)
    assert [m.label for m in only_knobs] == ["knob"]


# ---------------------------------------------------------------------------------------- building blocks
def test_voxel_fuser_majority_id_and_centroid():
    fuser = VoxelFuser(0.01)
    fuser.add(np.array([[0.001, 0, 0], [0.003, 0, 0], [0.005, 0, 0], [0.5, 0, 0]]), np.array([2, 2, 1, 3]))
    fuser.add(np.array([[0.007, 0, 0]]), np.array([1]))
    cloud = fuser.finish()
    np.testing.assert_allclose(cloud.points_world[:, 0], [0.004, 0.5], atol=1e-6)
    assert cloud.instance_ids.tolist() == [1, 3] and cloud.n_hits.tolist() == [4, 1]  # 2 vs 2: the smaller id


def test_dbscan_separates_two_blobs_and_flags_outliers():
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0, 0], 0.004, (200, 3))
    b = rng.normal([1, 0, 0], 0.004, (100, 3))
    labels = dbscan(np.concatenate([a, b, [[0.5, 0.5, 0.5]]]), 0.02, 5)
    assert set(labels[:200]) == {0} and set(labels[200:300]) == {1} and labels[300] == NOISE


# ---------------------------------------------------------------------------------------- errors and CLI
def _cli(argv):
    parser = argparse.ArgumentParser(prog="artisg")
    build_cmd.add_parser(parser.add_subparsers(dest="verb"))
    args = parser.parse_args(argv)
    return args.run(args)


def test_bad_scan_gives_scan_error_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad_scan"
    bad.mkdir()
    (bad / "scan.json").write_text("{not json")
    out = tmp_path / "g.npz"
    with pytest.raises(ScanError, match="scan.json"):
        _cli(["build", str(bad), "--out", str(out)])
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_label_segmenter_on_a_scan_without_instances_is_a_scan_error(tmp_path_factory):
    scan = _scan(tmp_path_factory, "noinst", build_object_scene("cabinet", CABINET_BAR_HANDLE_SEED), 5,
                 n_frames=2, with_instances=False)
    with pytest.raises(ScanError, match="geometric"):
        build_graph(scan, segmenter=LabelReadingSegmenter(), progress=False)


def _blank_scan(root, with_instances):
    """A valid 3-frame 64x48 scan whose depth images are all zero (no reading anywhere)."""
    with ScanWriter(root, PinholeIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5), with_instances=with_instances) as w:
        w.instance_labels = {1: "cabinet"}
        for i in range(3):
            w.add(np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64)), np.eye(4), 0.1 * i,
                  instances=np.ones((48, 64), np.int32) if with_instances else None)
    return root


@pytest.mark.parametrize("segmenter", [LabelReadingSegmenter(), GeometricSegmenter()], ids=["labels", "geometric"])
def test_a_scan_without_objects_is_a_failed_build(tmp_path, segmenter):
    """It built a graph of 0 objects, which `artisg build` saved over the old memory with exit code 0."""
    scan = load_scan(_blank_scan(tmp_path / "blank", with_instances=segmenter.reads_instances))
    with pytest.raises(ScanError, match=r"blank: no object found: 0 depth readings .* in 3 frames"):
        build_graph(scan, segmenter=segmenter, progress=False)


def test_cli_build_of_a_scan_without_objects_fails_and_keeps_the_old_memory(tmp_path, capsys):
    from artisg.cli.main import main

    scan = _blank_scan(tmp_path / "blank", with_instances=True)
    out = tmp_path / "g.npz"
    out.write_bytes(b"the old memory")
    rc = main(["--no-record", "build", str(scan), "--out", str(out), "--encoder", "none", "--json"])
    assert rc == 1 and out.read_bytes() == b"the old memory"  # the task failed on valid input: exit 1, not 2
    err = capsys.readouterr().err
    assert err.startswith("artisg: failed: ") and "no object found" in err and err.count("\n") == 1


def test_cli_build_writes_a_loadable_graph(tabletop, tmp_path, capsys):
    scan = tabletop[1]
    out = tmp_path / "g.npz"
    assert _cli(["build", str(scan.root), "--out", str(out), "--k", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    graph = load_graph(out)
    assert doc["n_objects"] == len(graph.objects) > 0 and doc["n_elements"] == len(graph.elements)
    assert doc["segmenter"] == "labels" and graph.meta["builder"]["k"] == 3
    with pytest.raises(SystemExit):  # argparse refuses it: "argument --k: must be an integer in 1..1000"
        _cli(["build", str(scan.root), "--out", str(out), "--k", "0"])


def test_any_label_and_instance_id_the_scan_format_allows_makes_valid_nodes():
    """Fresh fuzz draws: instance id 65535 (the format's largest) was refused by fusion's 15-bit packing after the
    scan had loaded, and a 500-character label made an object id over the 128-character node-id limit."""
    from artisg.graph.builder import MAX_SLUG_CHARS, _slug
    from artisg.graph.fusion import VoxelFuser
    from artisg.memory.nodes import check_node_id

    assert check_node_id(f"{_slug('x' * 500)}_0/handle_10") and len(_slug("x" * 500)) == MAX_SLUG_CHARS
    fuser = VoxelFuser(0.01)
    fuser.add(np.array([[0.5, 0.5, 0.5], [-100.0, 100.0, 3.0]]), np.array([65535, 1]))
    cloud = fuser.finish()
    assert sorted(cloud.instance_ids.tolist()) == [1, 65535]
    np.testing.assert_allclose(np.sort(cloud.points_world[:, 0]), [-100.0, 0.5], atol=1e-4)
