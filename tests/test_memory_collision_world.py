"""The collision world in the memory: format version 2 round trip, version-1 files, refused world members,
the lazy distance field, the build attaching a world, refinement keeping it, and the summary's line."""

import copy
import io
import json
import struct
import tracemalloc
import zipfile

import numpy as np
import pytest
from conftest import make_graph

from artisg.errors import GraphError, MemoryFileError
from artisg.memory import (FORMAT_VERSION, CollisionWorld, SceneGraph, Trajectory, VoxelState, load_graph,
                           save_graph)
from artisg.memory.collision_world import MAX_SIDE_VOXELS
from artisg.memory.scene_graph import collision_world_line

SEED = 0
EXACT = 0.0  # the states are stored bit-exact, and the same states give the same distance field
VOXEL_M = 0.02
GRID_SHAPE = (24, 18, 12)
ORIGIN_M = (-0.24, -0.18, -0.04)  # the floor z = 0 on a voxel face, two voxels above the grid's bottom
# Share of the random obstacle voxels in the synthetic grid: a few blobs, free space between them.
OBSTACLE_SHARE = 0.05
# Queries per distance comparison.
N_QUERIES = 500
# A forged member may make the loader allocate at most this much [bytes]; the valid memory is ~40 kB.
FORGED_PEAK_BYTES = 16 * 2**20
WORLD_MEMBER = "world.state.npy"


def synthetic_world(seed: int = SEED, unknown_is_occupied: bool = True) -> CollisionWorld:
    """A small world: floor slab occupied, random occupied voxels, free space, an unknown shell at the top."""
    rng = np.random.default_rng(seed)
    states = np.full(GRID_SHAPE, VoxelState.FREE, np.uint8)
    states[rng.random(GRID_SHAPE) < OBSTACLE_SHARE] = VoxelState.OCCUPIED
    states[:, :, :2] = VoxelState.OCCUPIED
    states[:, :, -2:] = VoxelState.UNKNOWN
    return CollisionWorld.from_states(ORIGIN_M, VOXEL_M, states, unknown_is_occupied)


def query_points(world: CollisionWorld, seed: int = SEED) -> np.ndarray:
    return np.random.default_rng(seed).uniform(world.origin_m, world.upper_m, (N_QUERIES, 3))


@pytest.fixture
def world_graph() -> SceneGraph:
    g = make_graph()
    g.collision_world = synthetic_world()
    return g


def load_error(path) -> str:
    with pytest.raises(MemoryFileError) as info:
        load_graph(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    return message


def members_of(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def write_members(path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, data in members.items():
            z.writestr(name, data)


def npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=False)
    return buf.getvalue()


def structure_of(members: dict[str, bytes]) -> dict:
    return json.loads(np.load(io.BytesIO(members["graph.json.npy"])).tobytes().decode())


def with_structure(members: dict[str, bytes], structure: dict) -> dict[str, bytes]:
    out = dict(members)
    out["graph.json.npy"] = npy_bytes(np.frombuffer(json.dumps(structure).encode(), np.uint8))
    return out


# ------------------------------------------------------------------------------------------------ round trip

@pytest.mark.parametrize("unknown_is_occupied", [True, False])
def test_round_trip_keeps_the_states_bit_exact_and_the_distances_equal(tmp_path, unknown_is_occupied):
    g = make_graph()
    g.collision_world = world = synthetic_world(unknown_is_occupied=unknown_is_occupied)
    back = load_graph(save_graph(g, tmp_path / "g.npz")).collision_world
    assert back.state_grid.dtype == np.uint8 and back.state_grid.shape == GRID_SHAPE
    assert np.array_equal(back.state_grid, world.state_grid)
    assert np.array_equal(back.origin_m, world.origin_m) and back.voxel_size_m == world.voxel_size_m
    assert back.unknown_is_occupied == unknown_is_occupied
    assert not back.sdf_computed  # loading pays no distance transform
    p = query_points(world)
    np.testing.assert_allclose(back.distance(p), world.distance(p), atol=EXACT, rtol=0)
    np.testing.assert_allclose(back.gradient(p), world.gradient(p), atol=EXACT, rtol=0)
    assert back.sdf_computed and np.array_equal(back.sdf_m, world.sdf_m)


def test_the_file_is_version_2_with_the_world_described_and_its_states_deflated(world_graph, tmp_path):
    path = save_graph(world_graph, tmp_path / "g.npz")
    members = members_of(path)
    structure = structure_of(members)
    assert structure["version"] == FORMAT_VERSION == 2
    entry = structure["collision_world"]
    assert entry == {"state": "world.state", "shape": list(GRID_SHAPE), "states": {"unknown": 0, "free": 1,
                                                                                    "occupied": 2},
                     "origin_m": list(ORIGIN_M), "voxel_size_m": VOXEL_M, "unknown_is_occupied": True}
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(WORLD_MEMBER)
    assert info.compress_type == zipfile.ZIP_DEFLATED and info.compress_size < info.file_size
    assert "sdf" not in " ".join(members)  # the distance field is recomputed, not stored


def test_a_graph_without_a_world_saves_version_2_with_a_null_entry(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    structure = structure_of(members_of(path))
    assert structure["version"] == 2 and structure["collision_world"] is None
    assert WORLD_MEMBER not in members_of(path)
    assert load_graph(path).collision_world is None


# ------------------------------------------------------------------------------------------------ versions

def _as_version_1(path) -> None:
    """Rewrite a saved world-less memory in the version-1 layout: the same members, no collision_world entry."""
    members = members_of(path)
    structure = structure_of(members)
    del structure["collision_world"]
    structure["version"] = 1
    write_members(path, with_structure(members, structure))


def test_a_version_1_file_loads_without_a_world(graph, tmp_path):
    path = save_graph(graph, tmp_path / "v1.npz")
    _as_version_1(path)
    back = load_graph(path)
    assert back.collision_world is None
    assert list(back.objects) == list(graph.objects) and back.edges == graph.edges
    assert "no collision world (a version-1 memory" in back.summary()
    resaved = structure_of(members_of(save_graph(back, tmp_path / "v2.npz")))
    assert resaved["version"] == 2 and resaved["collision_world"] is None  # saving migrates it


def test_a_version_1_file_naming_a_world_and_a_version_2_file_without_the_entry_are_refused(world_graph, tmp_path):
    path = save_graph(world_graph, tmp_path / "g.npz")
    members = members_of(path)
    structure = structure_of(members)
    structure["version"] = 1
    write_members(path, with_structure(members, structure))
    assert "'collision_world' is an entry of format version 2; this file says version 1" in load_error(path)
    structure["version"] = 2
    del structure["collision_world"]
    write_members(path, with_structure(members, structure))
    assert "no 'collision_world'" in load_error(path)


@pytest.mark.parametrize("version, expected", [(3, "version 3 is not supported (written by a newer ArtiSG?)"),
                                               (0, "version 0 is not supported"),
                                               (2.0, "version 2.0 is not supported")])
def test_other_versions_are_refused_in_one_line(graph, tmp_path, version, expected):
    path = save_graph(graph, tmp_path / "g.npz")
    members = members_of(path)
    structure = structure_of(members)
    structure["version"] = version
    write_members(path, with_structure(members, structure))
    message = load_error(path)
    assert expected in message and "reads versions 1 and 2" in message


# ------------------------------------------------------------------------------------------- refused members

def _truncated(members, structure):
    members[WORLD_MEMBER] = members[WORLD_MEMBER][:-100]


def _header_claims_4096_cubed(members, structure):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "|u1", "fortran_order": False,
                                               "shape": (MAX_SIDE_VOXELS,) * 3})
    members[WORLD_MEMBER] = buf.getvalue() + bytes(64)


def _json_claims_4096_cubed(members, structure):
    structure["collision_world"]["shape"] = [MAX_SIDE_VOXELS] * 3


def _array(value):
    def mutate(members, structure):
        members[WORLD_MEMBER] = npy_bytes(value)
    return mutate


def _entry(key, value):
    def mutate(members, structure):
        if value is None:
            del structure["collision_world"][key]
        else:
            structure["collision_world"][key] = value
    return mutate


def _missing_member(members, structure):
    del members[WORLD_MEMBER]


_STATES = synthetic_world().state_grid
BAD_WORLDS = {
    "truncated member": (_truncated, "holds"),
    "header claims 4096^3": (_header_claims_4096_cubed, "but it holds 64 bytes of data"),
    "JSON claims 4096^3": (_json_claims_4096_cubed, "each side must be in [2, 4096] voxels and the grid at most"),
    "float32 states": (_array(_STATES.astype(np.float32)), "allowed: uint8"),
    "int16 states": (_array(_STATES.astype(np.int16)), "allowed: uint8"),
    "bool states": (_array(_STATES.astype(bool)), "allowed: uint8"),
    "2-D states": (_array(_STATES.reshape(GRID_SHAPE[0], -1)), "graph.json declares (24, 18, 12)"),
    "4-D states": (_array(_STATES[..., None]), "at most 3 dimensions"),
    "another shape": (_array(_STATES[:-1]), "has shape (23, 18, 12), graph.json declares (24, 18, 12)"),
    "state 7": (_array(np.full(GRID_SHAPE, 7, np.uint8)), "state holds 7"),
    "missing member": (_missing_member, "array 'world.state' is missing"),
    "shape not 3 ints": (_entry("shape", [24, 18]), "shape must be a list of 3 integers"),
    "shape of floats": (_entry("shape", [24.0, 18, 12]), "shape must be a list of 3 integers"),
    "side of 1": (_entry("shape", [1, 18, 12]), "each side must be in [2, 4096]"),
    "other state values": (_entry("states", {"unknown": 0, "free": 2, "occupied": 1}), "states must be"),
    "state values as booleans": (_entry("states", {"unknown": False, "free": True, "occupied": 2}), "states must be"),
    "no origin": (_entry("origin_m", None), "has no 'origin_m'"),
    "origin of 2": (_entry("origin_m", [0.0, 0.0]), "origin_m must be a list of 3 numbers"),
    "origin 2 km away": (_entry("origin_m", [2000.0, 0.0, 0.0]), "origin_m must be 3 finite floats within"),
    "voxel size 0": (_entry("voxel_size_m", 0.0), "voxel_size_m must be a float scalar in [0.001, 1.0]"),
    "voxel size a string": (_entry("voxel_size_m", "0.02"), "voxel_size_m must be a finite number"),
    "unknown policy 1": (_entry("unknown_is_occupied", 1), "unknown_is_occupied must be true or false"),
    "state member a number": (_entry("state", 3), "state must be a string"),
    "entry a list": (lambda m, s: s.__setitem__("collision_world", [1]), "collision_world must be a JSON object"),
}


@pytest.mark.parametrize("case", sorted(BAD_WORLDS))
def test_a_bad_world_is_one_memory_file_error(world_graph, tmp_path, case):
    mutate, expected = BAD_WORLDS[case]
    path = save_graph(world_graph, tmp_path / "g.npz")
    members = members_of(path)
    structure = structure_of(members)
    mutate(members, structure)
    write_members(path, with_structure(members, structure))
    tracemalloc.start()
    try:
        message = load_error(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert expected in message, message
    assert peak < FORGED_PEAK_BYTES, (case, peak)


def test_a_directory_entry_promising_more_than_the_declared_grid_is_refused_before_reading(world_graph, tmp_path):
    path = save_graph(world_graph, tmp_path / "g.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        names = [i.filename for i in z.infolist()]
    at = -1
    for _ in range(names.index(WORLD_MEMBER) + 1):  # the member's central-directory entry
        at = data.index(b"PK\x01\x02", at + 1)
    struct.pack_into("<L", data, at + 24, 200 * 2**20)  # uncompressed size: 200 MiB, under the per-member cap
    path.write_bytes(bytes(data))
    tracemalloc.start()
    try:
        message = load_error(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert f"member 'world.state.npy' decompresses to {200 * 2**20} bytes, over the limit" in message
    assert peak < FORGED_PEAK_BYTES


def test_save_refuses_a_world_that_is_not_a_collision_world(tmp_path):
    with pytest.raises(GraphError, match="collision_world must be a CollisionWorld or None, got str"):
        g = make_graph()
        g.collision_world = "a grid"
        save_graph(g, tmp_path / "g.npz")
    assert not (tmp_path / "g.npz").exists()


# ------------------------------------------------------------------------------------------------ lazy field

def test_the_distance_field_is_computed_on_first_use_and_kept():
    world = synthetic_world()
    assert not world.sdf_computed
    first = world.distance(query_points(world))
    assert world.sdf_computed
    field = world.sdf_m
    assert field is world.sdf_m and not field.flags.writeable  # kept, read-only
    np.testing.assert_allclose(world.distance(query_points(world)), first, atol=EXACT, rtol=0)
    assert not world.without_points(query_points(world)[:5], radius_m=VOXEL_M).sdf_computed


def test_copies_share_the_immutable_world_and_a_replaced_grid_gets_its_own_field():
    import dataclasses

    world = synthetic_world()
    assert copy.deepcopy(world) is world and copy.copy(world) is world
    world.sdf_m
    free = dataclasses.replace(world, state_grid=np.full(GRID_SHAPE, VoxelState.FREE, np.uint8))
    assert not free.sdf_computed  # the old grid's field is not carried over
    assert np.all(free.distance(query_points(world)) > 0)


# ----------------------------------------------------------------------------------- refinement and summary

def test_refinement_keeps_the_static_graphs_world(world_graph):
    from artisg.memory.refine import DemonstrationEvidence, refine_graph

    n = 20
    poses = np.zeros((n, 7))
    poses[:, :3] = world_graph.elements["cabinet_0/handle_0"].points[0]
    poses[:, 0] += np.linspace(0.0, 0.2, n)  # a pull from the handle
    poses[:, 6] = 1.0
    demo = DemonstrationEvidence(Trajectory(np.linspace(0.0, 2.0, n), poses, np.ones(n)), name="pull")
    refined, decisions = refine_graph(world_graph, [demo])
    assert decisions[0].action in ("attached", "created")
    assert refined.collision_world is world_graph.collision_world
    refined_empty, _ = refine_graph(world_graph, [])
    assert refined_empty.collision_world is world_graph.collision_world


def test_the_summary_has_one_line_on_the_world(world_graph, graph):
    from artisg.cli.graph_cmd import graph_document

    lines = [line for line in world_graph.summary().splitlines() if "collision world" in line]
    shares = world_graph.collision_world.fractions()
    assert lines == [f"  collision world: 24 x 18 x 12 voxels of 2 cm, occupied {shares['occupied']:.3f}, free "
                     f"{shares['free']:.3f}, unknown {shares['unknown']:.3f} (unknown counts as an obstacle)"]
    assert collision_world_line(None) == ("no collision world (a version-1 memory or a build without one: rebuild "
                                          "it to plan against the whole scan)")
    assert "could not carve the scan (too big)" in collision_world_line(None, {"error": "too big"})
    doc = graph_document(world_graph)["collision_world"]
    assert doc["shape"] == list(GRID_SHAPE) and doc["voxel_size_m"] == VOXEL_M
    assert sum(doc["fractions"].values()) == pytest.approx(1.0)
    assert graph_document(graph)["collision_world"] is None


# -------------------------------------------------------------------------------------- the build attaches it

N_TABLETOP_FRAMES = 10
# A point of a surface that is no object lies at least this far from every object node's points [m].
AWAY_FROM_OBJECTS_M = 0.1
# Share of those points the world holds as obstacles within a voxel (as tests/test_collision_world.py: a
# reading only one ray ended in may stay unknown, and rarely one is carved).
MIN_NON_OBJECT_OBSTACLE_SHARE = 0.95
# Points sampled from each frame's instance-0 readings: every this-many-th one.
POINT_STEP = 50


@pytest.fixture(scope="module")
def tabletop_scan(tmp_path_factory):
    import artisg  # noqa: F401  (MUJOCO_GL before mujoco)
    from artisg.scan import load_scan
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_scene

    out = tmp_path_factory.mktemp("tabletop") / "scan"
    scan_scene(build_scene("tabletop", SEED), out, n_frames=N_TABLETOP_FRAMES, rng=np.random.default_rng(SEED),
               progress=False)
    return load_scan(out)


def test_the_build_attaches_a_world_that_holds_surfaces_that_are_no_object(tabletop_scan, tmp_path):
    from scipy.spatial import cKDTree

    from artisg.graph.builder import BuildParams, build_graph
    from artisg.graph.collision_world import CollisionWorldParams
    from artisg.graph.fusion import backproject, pixel_rays
    from artisg.graph.segmenter import LabelReadingSegmenter

    graph = build_graph(tabletop_scan, segmenter=LabelReadingSegmenter(), progress=False)
    world = graph.collision_world
    assert isinstance(world, CollisionWorld) and graph.meta["timing_s"]["collision_world"] > 0
    entry = graph.meta["collision_world"]
    assert entry["params"] == graph.meta["builder"]["params"]["collision_world"]
    assert entry["params"]["voxel_size_m"] == CollisionWorldParams().voxel_size_m == world.voxel_size_m
    assert entry["shape"] == list(world.shape)
    assert entry["fractions"] == pytest.approx(world.fractions(), abs=1e-6)

    rays = pixel_rays(tabletop_scan.intrinsics)
    points = []
    for frame in tabletop_scan.frames[::3]:
        depth = frame.depth_m()
        keep = (frame.instances() == 0) & (depth < CollisionWorldParams().max_range_m)
        p, _ = backproject(depth, rays, frame.T_world_cam, keep)
        points.append(p[::POINT_STEP])
    points = np.concatenate(points).astype(np.float64)
    objects = cKDTree(np.concatenate([o.points for o in graph.objects.values()]))
    away, _ = objects.query(points, k=1)
    surface = points[(points[:, 2] > 0.1) & (away >= AWAY_FROM_OBJECTS_M)]  # table top and walls, no floor
    assert len(surface) > 100
    assert np.mean(world.distance(surface) <= world.voxel_size_m) >= MIN_NON_OBJECT_OBSTACLE_SHARE

    back = load_graph(save_graph(graph, tmp_path / "g.npz"))
    assert np.array_equal(back.collision_world.state_grid, world.state_grid)
    assert back.meta["collision_world"] == entry

    none = build_graph(tabletop_scan, segmenter=LabelReadingSegmenter(), progress=False,
                       params=BuildParams(collision_world=None))
    assert none.collision_world is None and "collision_world" not in none.meta["timing_s"]
    assert "collision_world" not in none.meta and none.meta["builder"]["params"]["collision_world"] is None


def test_a_scan_too_large_for_a_world_still_builds_a_graph_and_says_why(tabletop_scan):
    from artisg.graph.builder import BuildParams, build_graph
    from artisg.graph.collision_world import CollisionWorldParams
    from artisg.graph.segmenter import LabelReadingSegmenter

    tiny = CollisionWorldParams(voxel_size_m=1e-3, pixel_stride=32)  # 1 mm voxels: far more than MAX_VOXELS
    graph = build_graph(tabletop_scan, segmenter=LabelReadingSegmenter(), progress=False,
                        params=BuildParams(collision_world=tiny))
    assert graph.collision_world is None and graph.objects
    assert "voxels" in graph.meta["collision_world"]["error"]
    assert "no collision world: the build could not carve the scan" in graph.summary()
