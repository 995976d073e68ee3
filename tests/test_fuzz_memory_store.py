"""Property tests of load_graph on mutated memory files: each loads, or raises MemoryFileError; nothing else.

Every test starts from one valid saved memory (conftest.make_graph with a small collision world, so that the
format-2 world member and its graph.json entry are in the corpus) and damages it: raw bytes, zip headers,
graph.json values and text, array members of other dtypes and shapes, forged .npy headers, the world's state
grid replaced by other uint8 grids. Seeded (derandomize) so a run is repeatable.
"""

import io
import json
import struct
import tracemalloc
import zipfile

import numpy as np
import pytest
from conftest import make_graph
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from artisg.errors import MemoryFileError
from artisg.memory import CollisionWorld, VoxelState, load_graph, save_graph

FUZZ = dict(derandomize=True, deadline=None, database=None, print_blob=False,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
# Examples per property: enough to reach every loader branch, few enough that the file runs in ~30 s on 2 cores.
N_EXAMPLES = 250
# A forged size may make the loader allocate at most this much [bytes]; the valid memory is ~30 kB.
FORGED_PEAK_BYTES = 16 * 2**20
_NPY_MAGIC = b"\x93NUMPY"
_CENTRAL = b"PK\x01\x02"
# Offsets and struct formats of the fields of a central-directory entry, and of a local header.
CENTRAL_FIELDS = [(4, "<H"), (6, "<H"), (8, "<H"), (10, "<H"), (16, "<L"), (20, "<L"), (24, "<L"), (28, "<H"),
                  (30, "<H"), (32, "<H"), (34, "<H"), (42, "<L")]
LOCAL_FIELDS = [(6, "<H"), (8, "<H"), (14, "<L"), (18, "<L"), (22, "<L"), (26, "<H"), (28, "<H")]
END_FIELDS = [(4, "<H"), (6, "<H"), (8, "<H"), (10, "<H"), (12, "<L"), (16, "<L"), (20, "<H")]


class Memory:
    """The valid memory: its file's bytes, its members' .npy bytes and its structure."""

    def __init__(self, path):
        self.raw = path.read_bytes()
        with zipfile.ZipFile(path) as z:
            self.members = {i.filename: z.read(i) for i in z.infolist()}
        with np.load(path, allow_pickle=False) as archive:
            self.arrays = {k: archive[k] for k in archive.files}
        self.structure = json.loads(self.arrays["graph.json"].tobytes().decode())


# The corpus memory's collision world: a grid this small keeps every load cheap; seeded states of all three kinds.
WORLD_SHAPE = (6, 5, 4)
WORLD_SEED = 0
WORLD_VOXEL_M = 0.05
WORLD_ORIGIN_M = (-0.15, -0.1, -0.05)
WORLD_MEMBER = "world.state"


def corpus_graph():
    g = make_graph()
    states = np.random.default_rng(WORLD_SEED).integers(0, len(VoxelState), WORLD_SHAPE).astype(np.uint8)
    g.collision_world = CollisionWorld.from_states(WORLD_ORIGIN_M, WORLD_VOXEL_M, states)
    return g


@pytest.fixture(scope="module")
def memory(tmp_path_factory):
    path = save_graph(corpus_graph(), tmp_path_factory.mktemp("valid") / "valid.npz")
    assert load_graph(path).collision_world.shape == WORLD_SHAPE
    m = Memory(path)
    assert WORLD_MEMBER in m.arrays and m.structure["collision_world"]["state"] == WORLD_MEMBER
    return m


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "g.npz"


def loads_or_refuses(path) -> None:
    """The property: load_graph returns a graph or raises one MemoryFileError naming the file, in one line."""
    try:
        load_graph(path)
    except MemoryFileError as exc:
        message = str(exc)
        assert message.startswith(f"{path}: ") and "\n" not in message, message


def write_archive(path, members: dict[str, bytes], method=zipfile.ZIP_DEFLATED) -> None:
    with zipfile.ZipFile(path, "w", method, compresslevel=1 if method == zipfile.ZIP_DEFLATED else None) as z:
        for name, data in members.items():
            z.writestr(name, data)


def npy_bytes(array: np.ndarray, version=None) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, version=version, allow_pickle=True)
    return buf.getvalue()


def with_structure_text(memory: Memory, text: str) -> dict[str, bytes]:
    members = dict(memory.members)
    members["graph.json.npy"] = npy_bytes(np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8))
    return members


# --- raw bytes ----------------------------------------------------------------------------------------------

positions = st.one_of(st.integers(0, 2**31), st.integers(-2048, -1))  # anywhere, or in the zip directory
byte_edits = st.one_of(
    st.tuples(st.just("flip"), positions, st.integers(1, 255)),
    st.tuples(st.just("truncate"), positions, st.just(0)),
    st.tuples(st.just("insert"), positions, st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("delete"), positions, st.integers(1, 64)),
)


def apply_edit(data: bytearray, edit) -> bytearray:
    kind, at, arg = edit
    if not data:
        return data
    at %= len(data)
    if kind == "flip":
        data[at] ^= arg
    elif kind == "truncate":
        del data[at:]
    elif kind == "insert":
        data[at:at] = arg
    else:
        del data[at:at + arg]
    return data


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(edits=st.lists(byte_edits, min_size=1, max_size=4))
def test_raw_byte_damage(memory, scratch, edits):
    data = bytearray(memory.raw)
    for edit in edits:
        data = apply_edit(data, edit)
    scratch.write_bytes(bytes(data))
    loads_or_refuses(scratch)


# --- zip headers --------------------------------------------------------------------------------------------

field_values = st.one_of(st.integers(0, 255), st.sampled_from([0, 1, 8, 12, 14, 99, 0x20, 0x41, 0x800, 0xFFFF,
                                                               0xFFFFFFFF, 2**31]), st.integers(0, 2**32 - 1))


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(record=st.sampled_from(["central", "local", "end"]), member=st.integers(0, 100), field=st.integers(0, 100),
       value=field_values, stored=st.booleans())
def test_zip_header_fields_forged(memory, scratch, record, member, field, value, stored):
    write_archive(scratch, memory.members, zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED)
    data = bytearray(scratch.read_bytes())
    with zipfile.ZipFile(scratch) as z:
        infos = z.infolist()
    if record == "end":
        at = data.rfind(b"PK\x05\x06")
        fields = END_FIELDS
    elif record == "local":
        at = infos[member % len(infos)].header_offset
        fields = LOCAL_FIELDS
    else:
        at = [i for i in range(len(data) - 3) if data[i:i + 4] == _CENTRAL][member % len(infos)]
        fields = CENTRAL_FIELDS
    offset, fmt = fields[field % len(fields)]
    struct.pack_into(fmt, data, at + offset, value % (1 << (8 * struct.calcsize(fmt))))
    scratch.write_bytes(bytes(data))
    loads_or_refuses(scratch)


# --- graph.json -----------------------------------------------------------------------------------------------

json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                         st.text(max_size=20), st.sampled_from(["cabinet_0", "o0.points", "graph.json", "e0.traj_t",
                                                                "revolute", "seen", "xyzw", "artisg-graph"]))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                 st.dictionaries(st.text(max_size=8), inner,
                                                                                 max_size=4)), max_leaves=12)


def value_paths(node, prefix=()):
    """Every path (tuple of keys and indices) to a value inside the structure."""
    yield prefix
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield from value_paths(child, (*prefix, key))


def replaced(structure, path, value):
    """A deep copy of `structure` with the value at `path` replaced (None at the root: delete nothing)."""
    out = json.loads(json.dumps(structure))
    if not path:
        return value
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


DELETE = object()
TEXT_EDITS = ["NaN", "-Infinity", "1e400", "-1e999", "1" + "0" * 400, "9" * 5000, "[" * 5000 + "]" * 5000,
              "{\"a\":" * 3000 + "1" + "}" * 3000, "\"\\ud800\"", "2.7", "true", "1.0", "\"1.5\""]


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(data=st.data(), edits=st.integers(1, 3))
def test_graph_json_values_replaced(memory, scratch, data, edits):
    structure = memory.structure
    for _ in range(edits):
        path = data.draw(st.sampled_from(list(value_paths(structure))[1:]))  # the root's case is in test_memory_store
        value = data.draw(st.one_of(json_values, st.just(DELETE)))
        structure = replaced(structure, path, value)
    text = json.dumps(structure, allow_nan=True)
    if data.draw(st.booleans()):  # a token json.dumps never writes, in place of one number or string
        spots = [i for i in range(2, len(text)) if text[i - 2:i] == ": " or text[i - 1] == "["]  # value starts
        if spots:
            at = data.draw(st.sampled_from(spots))
            end = at + 1
            while end < len(text) and text[end] not in ",]}":
                end += 1
            text = text[:at] + data.draw(st.sampled_from(TEXT_EDITS)) + text[end:]
    write_archive(scratch, with_structure_text(memory, text))
    loads_or_refuses(scratch)


# --- array members ----------------------------------------------------------------------------------------------

OTHER_DTYPES = [np.float16, np.float32, np.float64, np.int8, np.int64, np.uint16, np.bool_, np.complex64,
                np.complex128, "datetime64[s]", "timedelta64[ns]", "U3", "S3", np.longdouble, ">f8", ">i4",
                [("x", "<f4"), ("y", "<f4")], ("<f4", (3,))]


@st.composite
def other_arrays(draw, like: np.ndarray):
    dtype = np.dtype(draw(st.sampled_from(OTHER_DTYPES)))
    shape = draw(st.one_of(st.just(like.shape), array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6)))
    if dtype.kind in "fc" and draw(st.booleans()):
        return draw(arrays(dtype, shape))  # any values, NaN and inf included
    if draw(st.booleans()) and dtype.kind not in "V":
        return np.ones(shape, dtype) if dtype.kind not in "MmUS" else np.zeros(shape, dtype)
    return np.zeros(shape, dtype)


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(data=st.data())
def test_array_members_of_other_dtypes_and_shapes(memory, scratch, data):
    members = dict(memory.members)
    key = data.draw(st.sampled_from(sorted(memory.arrays)))
    like = memory.arrays[key]
    kind = data.draw(st.sampled_from(["array", "array", "object", "fortran", "version 2"]))
    if kind == "object":
        value = np.array([{"evil": 1}, None], dtype=object)
    else:
        value = data.draw(other_arrays(like))
        value = np.asfortranarray(value) if kind == "fortran" else value
    members[key + ".npy"] = npy_bytes(value, version=(2, 0) if kind == "version 2" else None)
    write_archive(scratch, members)
    loads_or_refuses(scratch)


# --- forged .npy headers ---------------------------------------------------------------------------------------

GOOD_DESCRS = ["<f4", "<f8", "<f2", ">f8"]
odd_descrs = st.one_of(st.sampled_from(["|u1", "<i8", "|b1", "|O", "<c8", "<M8[s]", "<U3", "|V12", "<f16", "xyz", "",
                                        "<f4x"]),
                       st.just([("x", "<f4")]), st.just([("a", "<f4", (3,))]), st.just(("<f4", (10**9, 10**9))),
                       st.integers(), st.none(), st.text(max_size=6))
dims = st.one_of(st.integers(0, 40), st.integers(-3, -1), st.sampled_from([10**12, 2**62, 2**63, 10**30, True]))


def rarely(draw) -> bool:
    """True one time in ten: most forged headers are well-formed, so that they reach the loader's own checks."""
    return draw(st.sampled_from([False] * 9 + [True]))


@st.composite
def npy_headers(draw) -> bytes:
    version = (3, 0) if rarely(draw) else draw(st.sampled_from([(1, 0), (2, 0)]))
    header = {}
    if rarely(draw):
        text = draw(st.text(max_size=80))
    else:
        header = {"descr": draw(odd_descrs) if rarely(draw) else draw(st.sampled_from(GOOD_DESCRS)),
                  "fortran_order": draw(st.integers(0, 2)) if rarely(draw) else draw(st.booleans()),
                  "shape": draw(dims) if rarely(draw) else tuple(draw(st.lists(dims, max_size=3)))}
        text = repr(header)
        if rarely(draw):  # keys missing, extra or odd
            text = text.replace(draw(st.sampled_from(["'descr'", "'shape'", "{", "}", ":"])), draw(st.text(max_size=4)))
    body = text.encode("utf-8", "surrogatepass") + b" " * draw(st.integers(0, 70)) + b"\n"
    size_format = "<H" if version[0] == 1 else "<I"
    length = draw(st.integers(0, 2**16 - 1 if version[0] == 1 else 2**32 - 1)) if rarely(draw) else len(body)
    head = _NPY_MAGIC + bytes(version) + struct.pack(size_format, length) + body
    data = draw(st.one_of(st.binary(max_size=256), st.integers(0, 64).map(lambda n: bytes(12 * n))))
    try:  # as often, exactly the data the header describes, if that is small
        shape, dtype = header["shape"], np.dtype(header["descr"])
        size = int(np.prod(shape)) * dtype.itemsize
        if draw(st.booleans()) and 0 <= size <= 2**14:
            data = draw(st.one_of(st.just(bytes(size)), st.binary(min_size=size, max_size=size)))
    except Exception:  # noqa: BLE001 - a forged header numpy cannot describe: keep the random data
        pass
    return head + data


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(data=st.data())
def test_forged_npy_headers(memory, scratch, data):
    members = dict(memory.members)
    name = data.draw(st.sampled_from(sorted(members)))
    members[name] = data.draw(npy_headers())
    write_archive(scratch, members)
    loads_or_refuses(scratch)


# --- memory: forged sizes cost nothing ----------------------------------------------------------------------------

@settings(**FUZZ, max_examples=40)
@given(data=st.data())
def test_forged_sizes_allocate_nothing_big(memory, scratch, data):
    """Headers claiming huge shapes and directory entries claiming huge sizes are refused before allocating."""
    members = dict(memory.members)
    name = data.draw(st.sampled_from(sorted(members)))
    rows = data.draw(st.sampled_from([10**12 // 12, 2**40, 10**7, 2**25, 3 * 10**8]))
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": data.draw(st.sampled_from(["<f4", "<f8", "|u1"])),
                                               "fortran_order": False, "shape": (rows, 3)})
    members[name] = buf.getvalue() + bytes(12 * data.draw(st.integers(0, 8)))
    write_archive(scratch, members)
    raw = bytearray(scratch.read_bytes())
    if data.draw(st.booleans()):  # and a directory entry that declares a huge uncompressed size
        entries = [i for i in range(len(raw) - 3) if raw[i:i + 4] == _CENTRAL]
        at = data.draw(st.sampled_from(entries))
        struct.pack_into("<L", raw, at + 24, data.draw(st.sampled_from([2**32 - 1, 2**28, 2**28 - 1, 770 * 10**6])))
    scratch.write_bytes(bytes(raw))
    tracemalloc.start()
    try:
        loads_or_refuses(scratch)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < FORGED_PEAK_BYTES, peak


# --- the collision world's state grid ------------------------------------------------------------------------

# Sides of the replacement grids and of the shapes graph.json declares: 0 and 1 are below the minimum of 2.
world_sides = st.integers(0, 8)


@settings(**FUZZ, max_examples=N_EXAMPLES)
@given(data=st.data())
def test_world_state_grids_and_declared_shapes_replaced(memory, scratch, data):
    """The world member replaced by a uint8 grid of any shape and values, graph.json's shape by any."""
    structure = json.loads(json.dumps(memory.structure))
    shape = data.draw(st.one_of(st.just(WORLD_SHAPE), array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=8)))
    values = data.draw(st.sampled_from(["valid", "any", "zeros"]))
    if values == "any":
        grid = data.draw(arrays(np.uint8, shape))
    else:
        grid = np.zeros(shape, np.uint8) if values == "zeros" else np.full(shape, VoxelState.FREE, np.uint8)
    if data.draw(st.booleans()):
        grid = np.asfortranarray(grid)
    if data.draw(st.booleans()):
        structure["collision_world"]["shape"] = data.draw(st.one_of(
            st.just(list(shape)), st.lists(world_sides, min_size=0, max_size=4),
            st.lists(st.sampled_from([2, 4096, 4097, 2**31, 2**62, -1]), min_size=3, max_size=3)))
    members = with_structure_text(memory, json.dumps(structure))
    members[WORLD_MEMBER + ".npy"] = npy_bytes(grid)
    write_archive(scratch, members)
    loads_or_refuses(scratch)
