"""The versioned on-disk format of the scene-graph memory: save atomically, load with validation.

A memory file is one NumPy ``.npz`` archive (a zip) that needs no pickle:

- member ``graph.json``: the structure as UTF-8 JSON (format name, version, nodes,
  edges, articulations, metadata), stored as a uint8 array;
- one array member per point cloud, feature vector and trajectory, named in the JSON;
- (version 2) member ``world.state``: the collision world's voxel states, uint8 (nx, ny, nz), described by the
  JSON's ``collision_world`` entry (origin, voxel size, unknown policy); its distance field is not stored.
- an element's optional ``joint_state``: how far it stands open [rad or m from closed], as the robot left it;
  absent (every file before it, and a closed element) = 0.

Version 1 files (no collision world) still load, with ``collision_world=None``; saving writes version 2.

The loader reads the zip and the ``.npy`` headers itself, within the size limits below, so a
hostile file costs no more memory than a real one; every problem is one ``MemoryFileError``.
The full format and its limits are documented in docs/memory_format.md.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import struct
import tokenize
import warnings
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO, Callable

import numpy as np

from artisg.atomic import atomic_write
from artisg.errors import GraphError, MemoryFileError
from artisg.memory.articulation import Articulation, Trajectory
from artisg.memory.collision_world import CollisionWorld, VoxelState, check_grid_shape
from artisg.memory.nodes import ElementNode, ObjectNode, check_node_id
from artisg.memory.scene_graph import SceneGraph
from artisg.strict_json import JSONRefused, brief, loads_strict
from artisg.transforms import QUAT_ORDER

FORMAT_NAME = "artisg-graph"
# The version save_graph writes; version 2 added the collision world (docs/memory_format.md, "Versions").
FORMAT_VERSION = 2
# Versions load_graph reads: 1 (no collision world: loads with collision_world=None) and 2.
READABLE_VERSIONS = (1, 2)
# The member holding the collision world's voxel states, and the graph.json entry describing it.
_WORLD_STATE_KEY = "world.state"
_WORLD_ENTRY = "collision_world"
# The state values the file's uint8 grid uses, by name (VoxelState): written, and checked on load.
_WORLD_STATE_VALUES = {s.name.lower(): int(s.value) for s in VoxelState}
_STRUCTURE_KEY = "graph.json"
_NPY_SUFFIX = ".npy"

# Limits of a memory file (docs/memory_format.md, "Limits"); real memories stay far below them.
# One member decompresses to at most this [bytes]: a 22M-point float32 cloud; real object clouds hold <= ~1e6.
MAX_MEMBER_BYTES = 256 * 2**20
# All members together (declared, and read) at most this [bytes]: a small file cannot expand to gigabytes of RAM.
MAX_TOTAL_BYTES = 512 * 2**20
# graph.json at most this [bytes]: thousands of nodes take ~1 MB, and parsing needs several times the text in RAM.
MAX_STRUCTURE_BYTES = 16 * 2**20
# At most this many members: the plain zip directory's count limit (the loader refuses zip64 directories).
MAX_MEMBERS = 65535
# The zip directory at most this [bytes]: MAX_MEMBERS entries of ~70 bytes; zipfile builds an object per entry.
MAX_DIRECTORY_BYTES = 8 * 2**20
# JSON nesting at most this deep: the format nests 4 levels and meta a few more; deeper only exhausts the stack.
MAX_JSON_DEPTH = 64
# Arrays have at most this many dimensions: points and poses are 2-D; features, timestamps and quality 1-D.
MAX_ARRAY_NDIM = 2
# Room for a member's .npy header beside its data when save_graph checks sizes [bytes] (numpy writes 128).
_NPY_HEADER_ALLOWANCE = 256
# The longest .npy header the world's state member may have [bytes]: magic, version, length field and the
# 65535 bytes of text a format 1.0 header can hold; its data is exactly the grid the JSON declares.
_NPY_MAX_HEADER_BYTES = 10 + 2**16
# The world's state member is 3-D (nx, ny, nz); every other array member at most MAX_ARRAY_NDIM.
_WORLD_STATE_NDIM = 3
# Library error messages quoted in ours are cut to this many characters (a forged header can be 10 kB).
_MAX_DETAIL_CHARS = 200

# (dtype kind, item sizes, words for messages) of the array members and of graph.json.
_FLOAT_MEMBER = ("f", (2, 4, 8), "real floating point (float16, float32 or float64)")
_BYTES_MEMBER = ("u", (1,), "uint8 (the UTF-8 bytes of the JSON)")
_STATE_MEMBER = ("u", (1,), "uint8 (the collision world's voxel states)")
# Compression methods np.savez and np.savez_compressed write; zipfile's others (bzip2, lzma) are refused.
_ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
# What zipfile raises on damaged or crafted archives (bad CRC, bad deflate stream, bad headers and extra fields,
# offsets before the file's start: OSError).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError, RuntimeError,
               struct.error, KeyError, IndexError, OverflowError)
# What numpy's .npy header parser (ast.literal_eval of the header text) raises on forged headers.
_NPY_HEADER_ERRORS = (ValueError, TypeError, SyntaxError, RecursionError, tokenize.TokenError, KeyError,
                      IndexError, OverflowError, struct.error)
# The zip end-of-directory record: its signature, its size without comment (the smallest zip), and how far
# before the end zipfile searches for it (a comment is at most 64 kB).
_END_SIGNATURE, _END_SIZE, _END_WINDOW = b"PK\x05\x06", 22, 1 << 16
# The zip64 end-of-directory locator, which sits just before the end record: its signature and size.
_ZIP64_SIGNATURE, _ZIP64_LOCATOR_SIZE = b"PK\x06\x07", 20
# The first bytes of a zip member header and of a bare .npy file.
_ZIP_MAGIC, _NPY_MAGIC = b"PK\x03\x04", b"\x93NUMPY"
_JSON_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", int: "an integer",
                    float: "a number", type(None): "null"}

ArrayReader = Callable[[str, str], np.ndarray]
# Reads the world's state member: (member name, the (nx, ny, nz) the JSON declares, what for messages).
StateReader = Callable[[str, tuple[int, int, int], str], np.ndarray]


def save_graph(graph: SceneGraph, path: str | os.PathLike) -> Path:
    """Validate ``graph`` and write it to ``path`` atomically.

    The archive is written to a temporary file beside ``path`` and moved over it with
    ``os.replace`` only once complete, so a crash during the save leaves the previous
    file intact and no partial file behind. What is written is checked as ``load_graph``
    checks it, so a saved memory always loads.

    Raises:
        GraphError: if the graph breaks an invariant, holds a non-finite or non-float array,
            has metadata that is not plain JSON (NaN, numpy values...) or exceeds the file's limits.
        MemoryFileError: if the folder does not exist, or the disk refuses the write (full,
            read-only, no permission); the previous file is then unchanged.

    Returns:
        The path written.
    """
    path = Path(path)
    graph.validate()
    structure, arrays = _to_structure(graph)
    text = _dump_structure(structure)
    _check_savable(text, arrays)
    arrays[_STRUCTURE_KEY] = np.frombuffer(text, dtype=np.uint8)
    if not path.parent.is_dir():
        raise MemoryFileError(path, f"folder {path.parent} does not exist")
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays), error=MemoryFileError)
    return path


def load_graph(path: str | os.PathLike) -> SceneGraph:
    """Load and validate a memory file.

    Raises:
        MemoryFileError: naming the file and the problem in one line, for any bad file: missing,
            a directory, not a zip archive, corrupt or truncated, over the size limits, of another
            format or version, or inconsistent (dangling edge, NaN axis, wrong type, bad array
            dtype or shape...). No other exception escapes for any content of the file.
    """
    path = Path(path)
    _check_regular_file(path)
    try:
        with open(path, "rb") as fp:
            _check_zip_directory(path, fp)
            try:
                archive = zipfile.ZipFile(fp)
            except _ZIP_ERRORS as exc:
                raise MemoryFileError(path, f"corrupt or truncated archive ({_describe(exc)})") from None
            with archive:
                members = _Members(path, archive)
                try:
                    structure = _parse_structure(members.structure())
                except GraphError as exc:
                    raise MemoryFileError(path, str(exc)) from None
                _check_header(path, structure)
                try:
                    return _from_structure(structure, members.array, members.world_state)
                except GraphError as exc:
                    raise MemoryFileError(path, f"inconsistent memory: {exc}") from None
    except OSError as exc:
        raise MemoryFileError(path, f"cannot be read ({_describe(exc)})") from None


def _check_regular_file(path: Path) -> None:
    try:
        mode = path.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        raise MemoryFileError(path, "no such memory file") from None
    except (OSError, ValueError) as exc:
        raise MemoryFileError(path, f"cannot be read ({_describe(exc)})") from None
    if stat.S_ISDIR(mode):
        raise MemoryFileError(path, "is a directory, not a memory file (an .npz archive)")
    if not stat.S_ISREG(mode):
        raise MemoryFileError(path, "is not a regular file (a memory file is an .npz archive)")


def _check_zip_directory(path: Path, fp: BinaryIO) -> None:
    """Refuse a file that is not a zip archive, or whose directory is over the limit, before zipfile reads it.

    Finds the end record as zipfile does (the last 22 bytes, else the last signature in the last 64 kB).
    """
    head = fp.read(len(_NPY_MAGIC))
    if head.startswith(_NPY_MAGIC):
        raise MemoryFileError(path, "not a memory archive (a bare .npy array, expected an .npz archive)")
    size = fp.seek(0, os.SEEK_END)
    if size < _END_SIZE:
        raise MemoryFileError(path, f"not an .npz (zip) archive: {size} bytes, shorter than the smallest zip "
                                    f"archive ({_END_SIZE} bytes)")
    start = max(size - _END_WINDOW - _END_SIZE - _ZIP64_LOCATOR_SIZE, 0)
    fp.seek(start)
    tail = fp.read()
    if tail[-_END_SIZE:].startswith(_END_SIGNATURE) and tail[-2:] == b"\0\0":
        at = len(tail) - _END_SIZE
    else:
        at = tail.rfind(_END_SIGNATURE, max(len(tail) - _END_WINDOW - _END_SIZE, 0))
        if at < 0 or at + _END_SIZE > len(tail):
            if head.startswith(_ZIP_MAGIC):
                raise MemoryFileError(path, "corrupt or truncated archive: it starts as a zip archive but has "
                                            "no zip directory at its end")
            raise MemoryFileError(path, f"not an .npz (zip) archive: no zip signature (it starts with bytes "
                                        f"{head[:4].hex(' ')}, a zip archive with 50 4b 03 04)")
    if at >= _ZIP64_LOCATOR_SIZE and tail[at - _ZIP64_LOCATOR_SIZE:].startswith(_ZIP64_SIGNATURE):
        raise MemoryFileError(path, f"zip64 archive: a memory file has at most {MAX_MEMBERS} members and "
                                    f"{MAX_TOTAL_BYTES} bytes, a plain zip directory")
    directory_bytes = struct.unpack("<L", tail[at + 12:at + 16])[0]
    if directory_bytes > MAX_DIRECTORY_BYTES:
        raise MemoryFileError(path, f"zip directory of {directory_bytes} bytes exceeds the limit of "
                                    f"{MAX_DIRECTORY_BYTES} bytes ({MAX_MEMBERS} members)")
    fp.seek(0)


class _Members:
    """The .npy members of an open memory archive, by name without ".npy", read within the size limits.

    Every read counts against MAX_TOTAL_BYTES, so a JSON that names one big member many times is refused too.
    """

    def __init__(self, path: Path, archive: zipfile.ZipFile):
        self.path = path
        self._archive = archive
        infos = archive.infolist()
        if len(infos) > MAX_MEMBERS:
            raise MemoryFileError(path, f"{len(infos)} members exceed the limit of {MAX_MEMBERS}")
        declared = sum(info.file_size for info in infos)
        if declared > MAX_TOTAL_BYTES:
            raise MemoryFileError(path, f"members declare {declared} bytes uncompressed, over the limit of "
                                        f"{MAX_TOTAL_BYTES} bytes for a memory file")
        self._infos = {i.filename[:-len(_NPY_SUFFIX)]: i for i in infos if i.filename.endswith(_NPY_SUFFIX)}
        self._left = MAX_TOTAL_BYTES

    def structure(self) -> bytes:
        """The bytes of graph.json."""
        if _STRUCTURE_KEY not in self._infos:
            raise MemoryFileError(self.path, f"no {_STRUCTURE_KEY} member: not an ArtiSG memory file")
        raw = _npy_array(self.path, _STRUCTURE_KEY, self._read(_STRUCTURE_KEY, MAX_STRUCTURE_BYTES), _BYTES_MEMBER)
        if raw.ndim != 1:
            raise MemoryFileError(self.path, f"{_STRUCTURE_KEY} must be a 1-D byte array, got shape {raw.shape}")
        return raw.tobytes()

    def array(self, key: str, what: str) -> np.ndarray:
        """The float array member `key` (a name from the JSON), for `what` (e.g. "object a points")."""
        if key not in self._infos:
            raise GraphError(f"{what}: array {brief(key)} is missing from the archive")
        return _npy_array(self.path, key, self._read(key, MAX_MEMBER_BYTES), _FLOAT_MEMBER)

    def world_state(self, key: str, shape: tuple[int, int, int], what: str) -> np.ndarray:
        """The uint8 state grid member `key` of the (already bounded) `shape` the JSON declares: its directory
        entry may not promise more than that grid and a header, and its header must declare exactly it."""
        if key not in self._infos:
            raise GraphError(f"{what}: array {brief(key)} is missing from the archive")
        limit = min(math.prod(shape) + _NPY_MAX_HEADER_BYTES, MAX_MEMBER_BYTES)
        state = _npy_array(self.path, key, self._read(key, limit), _STATE_MEMBER, max_ndim=_WORLD_STATE_NDIM)
        if state.shape != shape:
            raise GraphError(f"{what}: array {brief(key)} has shape {state.shape}, graph.json declares {shape}")
        return state

    def _read(self, key: str, limit: int) -> bytes:
        info = self._infos[key]
        name = brief(info.filename)
        if info.flag_bits & 0x1:
            raise MemoryFileError(self.path, f"member {name} is encrypted; memory files are not")
        if info.compress_type not in _ZIP_METHODS:
            raise MemoryFileError(self.path, f"member {name} uses zip compression method {info.compress_type}; "
                                             f"allowed: {', '.join(f'{k} ({v})' for k, v in _ZIP_METHODS.items())}")
        if info.file_size > limit:
            raise MemoryFileError(self.path, f"member {name} decompresses to {info.file_size} bytes, over the "
                                             f"limit of {limit} bytes for it")
        if info.file_size > self._left:
            raise MemoryFileError(self.path, f"member {name} decompresses to {info.file_size} bytes, over the "
                                             f"limit of {MAX_TOTAL_BYTES} bytes read from one memory file "
                                             f"({self._left} left)")
        try:
            with self._archive.open(info) as f:
                data = f.read(info.file_size + 1)
        except _ZIP_ERRORS as exc:
            raise MemoryFileError(self.path, f"member {name} is corrupt ({_describe(exc)})") from None
        if len(data) != info.file_size:
            raise MemoryFileError(self.path, f"member {name} is corrupt or truncated: it holds {len(data)} bytes, "
                                             f"its directory entry says {info.file_size}")
        self._left -= len(data)
        return data


def _npy_array(path: Path, key: str, data: bytes, allowed: tuple[str, tuple[int, ...], str],
               max_ndim: int = MAX_ARRAY_NDIM) -> np.ndarray:
    """Parse the .npy bytes of member `key`; its header must describe exactly the data that follows it."""
    name = brief(key + _NPY_SUFFIX)
    fp = io.BytesIO(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns when it has to filter a Python 2 header
            version = np.lib.format.read_magic(fp)
            if version == (1, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(fp)
            elif version == (2, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(fp)
            else:
                raise MemoryFileError(path, f"member {name} has .npy format version {version}; allowed: (1, 0), (2, 0)")
    except _NPY_HEADER_ERRORS as exc:
        raise MemoryFileError(path, f"member {name} is not a valid .npy array ({_describe(exc)})") from None
    kind, itemsizes, words = allowed
    if dtype.hasobject:
        raise MemoryFileError(path, f"member {name} holds pickled (object) data; memory files hold plain arrays")
    if dtype.kind != kind or dtype.itemsize not in itemsizes or dtype.shape:
        raise MemoryFileError(path, f"member {name} has dtype {brief(str(dtype))}; allowed: {words}")
    if len(shape) > max_ndim or not all(not isinstance(d, bool) and d >= 0 for d in shape):
        raise MemoryFileError(path, f"member {name} has shape {brief(shape)}; allowed: at most {max_ndim} "
                                    "dimensions, none negative")
    count = math.prod(shape)
    offset = fp.tell()
    if count * dtype.itemsize != len(data) - offset:
        raise MemoryFileError(path, f"member {name}: its header declares shape {brief(shape)} of {dtype} "
                                    f"({count * dtype.itemsize} bytes) but it holds {len(data) - offset} bytes of data")
    if max(shape, default=0) > MAX_MEMBER_BYTES:  # only an empty array gets here with such a dimension
        raise MemoryFileError(path, f"member {name} has shape {brief(shape)}; allowed: dimensions up to "
                                    f"{MAX_MEMBER_BYTES}")
    flat = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return flat.reshape(shape, order="F" if fortran_order else "C").copy()


def _parse_structure(raw: bytes) -> dict:
    """graph.json's bytes as a JSON object of finite numbers, int64 integers and UTF-8 strings; GraphError if not."""
    try:
        structure = loads_strict(raw, max_depth=MAX_JSON_DEPTH, int64=True, allow_duplicate_keys=True)
    except JSONRefused as exc:
        raise GraphError(f"{_STRUCTURE_KEY}: {exc}") from None
    if not isinstance(structure, dict):
        raise GraphError(f"{_STRUCTURE_KEY} must hold a JSON object, got {_json_type(structure)}")
    return structure


def _check_header(path: Path, structure: dict) -> None:
    if structure.get("format") != FORMAT_NAME:
        raise MemoryFileError(path, f"format is {brief(structure.get('format'))}, expected {FORMAT_NAME!r}")
    version = structure.get("version")
    if type(version) is not int or version not in READABLE_VERSIONS:
        newer = " (written by a newer ArtiSG?)" if type(version) is int and version > FORMAT_VERSION else ""
        raise MemoryFileError(
            path, f"format version {brief(version)} is not supported{newer}: this ArtiSG reads versions "
                  f"{' and '.join(map(str, READABLE_VERSIONS))}, integers"
        )
    if structure.get("quaternion_order") != QUAT_ORDER:
        raise MemoryFileError(
            path, f"quaternion order {brief(structure.get('quaternion_order'))} is not supported "
                  f"(expected {QUAT_ORDER!r})"
        )


def _to_structure(graph: SceneGraph) -> tuple[dict, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {}

    def put(key: str, value: np.ndarray) -> str:
        arrays[key] = value
        return key

    objects = [
        {
            "id": o.id,
            "label": o.label,
            "feature": put(f"o{i}.feature", o.feature),
            "points": put(f"o{i}.points", o.points),
        }
        for i, o in enumerate(graph.objects.values())
    ]
    elements = []
    for i, e in enumerate(graph.elements.values()):
        entry = {
            "id": e.id,
            "label": e.label,
            "source": e.source,
            "n_demonstrations": e.n_demonstrations,
            "feature": put(f"e{i}.feature", e.feature),
            "points": put(f"e{i}.points", e.points),
            "articulation": None,
            "trajectory": None,
        }
        if e.articulation is not None:
            a = e.articulation
            entry["articulation"] = {
                "type": a.type,
                "axis_point": a.axis_point.tolist(),
                "axis_direction": a.axis_direction.tolist(),
                "range": a.range,
                "residual": a.residual,
            }
        if e.joint_state:  # optional: a closed element (as scanned) has no key, as every memory before it
            entry["joint_state"] = e.joint_state
        if e.trajectory is not None:
            tr = e.trajectory
            entry["trajectory"] = {
                "t": put(f"e{i}.traj_t", tr.t),
                "poses": put(f"e{i}.traj_poses", tr.poses),
                "quality": put(f"e{i}.traj_quality", tr.quality),
            }
        elements.append(entry)
    structure = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "quaternion_order": QUAT_ORDER,
        "frame": "world",
        "units": {"length": "m", "angle": "rad", "time": "s"},
        "meta": graph.meta,
        "objects": objects,
        "elements": elements,
        "edges": [{"element": el, "object": ob} for el, ob in graph.edges],
        _WORLD_ENTRY: None,
    }
    world = graph.collision_world
    if world is not None:
        structure[_WORLD_ENTRY] = {
            "state": put(_WORLD_STATE_KEY, world.state_grid),
            "shape": list(world.shape),
            "states": dict(_WORLD_STATE_VALUES),
            "origin_m": world.origin_m.tolist(),
            "voxel_size_m": world.voxel_size_m,
            "unknown_is_occupied": world.unknown_is_occupied,
        }
    return structure, arrays


def _dump_structure(structure: dict) -> bytes:
    try:
        return json.dumps(structure, allow_nan=False, indent=1).encode("utf-8")
    except (ValueError, TypeError, RecursionError) as exc:  # only meta is free-form
        raise GraphError(f"the graph's meta cannot be saved as JSON ({_describe(exc)}); allowed: str, finite "
                         "int and float, bool, None, lists and dicts") from None


def _check_savable(text: bytes, arrays: dict[str, np.ndarray]) -> None:
    """Refuse to write what load_graph would refuse: the same structure checks, dtypes and size limits."""
    if len(arrays) + 1 > MAX_MEMBERS:
        raise GraphError(f"the graph needs {len(arrays) + 1} archive members, over the limit of {MAX_MEMBERS}")
    if len(text) > MAX_STRUCTURE_BYTES:
        raise GraphError(f"the graph's {_STRUCTURE_KEY} takes {len(text)} bytes, over the limit of "
                         f"{MAX_STRUCTURE_BYTES}")
    sizes = {key: a.nbytes + _NPY_HEADER_ALLOWANCE for key, a in arrays.items()}
    big = [key for key, n in sizes.items() if n > MAX_MEMBER_BYTES]
    if big:
        raise GraphError(f"array {big[0]} takes {sizes[big[0]]} bytes, over the limit of {MAX_MEMBER_BYTES} per array")
    if sum(sizes.values()) + len(text) > MAX_TOTAL_BYTES:
        raise GraphError(f"the graph's arrays take {sum(sizes.values())} bytes, over the limit of {MAX_TOTAL_BYTES} "
                         "for a memory file")

    def array(key: str, what: str) -> np.ndarray:
        value = arrays[key]
        kind, itemsizes, words = _FLOAT_MEMBER
        if value.dtype.kind != kind or value.dtype.itemsize not in itemsizes or value.ndim > MAX_ARRAY_NDIM:
            raise GraphError(f"{what} has dtype {value.dtype} and shape {value.shape}; allowed: {words}, "
                             f"at most {MAX_ARRAY_NDIM}-D")
        return value

    def world_state(key: str, shape: tuple[int, int, int], what: str) -> np.ndarray:
        value = arrays[key]
        if value.dtype != np.uint8 or value.shape != shape:
            raise GraphError(f"{what} has dtype {value.dtype} and shape {value.shape}; allowed: uint8 {shape}")
        return value

    _from_structure(_parse_structure(text), array, world_state)


def _from_structure(structure: dict, array: ArrayReader, world_state: StateReader) -> SceneGraph:
    graph = SceneGraph(meta=_meta(structure), collision_world=_collision_world(structure, world_state))
    for i, entry in enumerate(_list(structure, "objects")):
        graph.add_object(_object_node(_object(entry, f"objects[{i}]"), f"objects[{i}]", array))
    parents = _parents(structure)
    element_ids = set()
    for i, entry in enumerate(_list(structure, "elements")):
        where = f"elements[{i}]"
        entry = _object(entry, where)
        eid = check_node_id(_required(entry, "id", where))
        element_ids.add(eid)
        if eid not in parents:
            raise GraphError(f"element {eid!r} has no edge to a parent object")
        if parents[eid] not in graph.objects:
            raise GraphError(f"dangling edge: element {eid!r} -> missing object {parents[eid]!r}")
        graph.add_element(_element_node(entry, eid, parents[eid], array))
    extra = set(parents) - element_ids
    if extra:
        raise GraphError(f"dangling edge: missing element(s) {brief(sorted(extra))}")
    return graph.validate()


def _collision_world(structure: dict, world_state: StateReader) -> CollisionWorld | None:
    """The collision world the structure describes: None in a version-1 file or where the entry is null.

    The entry's shape is bounded (check_grid_shape) before its member is read; the world's own checks
    (CollisionWorld.from_arrays, GraphError) follow. Its distance field is computed on first use."""
    if structure.get("version") == 1:
        if _WORLD_ENTRY in structure:
            raise GraphError(f"{_WORLD_ENTRY!r} is an entry of format version 2; this file says version 1")
        return None
    entry = _required(structure, _WORLD_ENTRY, "graph.json (format version 2)")
    if entry is None:
        return None
    where = _WORLD_ENTRY
    entry = _object(entry, where)
    key = _string(_required(entry, "state", where), f"{where} state")
    shape_list = _required(entry, "shape", where)
    if not isinstance(shape_list, list) or len(shape_list) != 3 or any(type(n) is not int for n in shape_list):
        raise GraphError(f"{where} shape must be a list of 3 integers (nx, ny, nz), got {brief(shape_list)}")
    shape = check_grid_shape(tuple(shape_list))
    states = _required(entry, "states", where)
    if states != _WORLD_STATE_VALUES or any(type(v) is not int for v in _object(states, f"{where} states").values()):
        raise GraphError(f"{where} states must be {_WORLD_STATE_VALUES} (VoxelState), got {brief(states)}")
    origin = _numbers(_required(entry, "origin_m", where), f"{where} origin_m", 3)
    size = _number(_required(entry, "voxel_size_m", where), f"{where} voxel_size_m")
    flag = _required(entry, "unknown_is_occupied", where)
    if type(flag) is not bool:
        raise GraphError(f"{where} unknown_is_occupied must be true or false, got {brief(flag)}")
    state = world_state(key, shape, f"{where} state")
    return CollisionWorld.from_arrays({"state": state, "origin_m": np.array(origin, np.float64),
                                       "voxel_size_m": np.array(size, np.float64),
                                       "unknown_is_occupied": np.array(flag)})


def _object_node(entry: dict, where: str, array: ArrayReader) -> ObjectNode:
    oid = check_node_id(_required(entry, "id", where))
    return ObjectNode(
        id=oid,
        label=_required(entry, "label", where),
        feature=array(_string(_required(entry, "feature", where), f"object {oid} feature"), f"object {oid} feature"),
        points=array(_string(_required(entry, "points", where), f"object {oid} points"), f"object {oid} points"),
    )


def _element_node(entry: dict, eid: str, parent: str, array: ArrayReader) -> ElementNode:
    where = f"element {eid}"
    art = entry.get("articulation")
    traj = entry.get("trajectory")
    return ElementNode(
        id=eid,
        label=_required(entry, "label", where),
        parent_id=parent,
        feature=array(_string(_required(entry, "feature", where), f"{where} feature"), f"{where} feature"),
        points=array(_string(_required(entry, "points", where), f"{where} points"), f"{where} points"),
        articulation=None if art is None else _articulation(_object(art, f"{where} articulation"), where),
        trajectory=None if traj is None else _trajectory(_object(traj, f"{where} trajectory"), where, array),
        source=_string(entry.get("source", "seen"), f"{where} source"),
        n_demonstrations=_integer(entry.get("n_demonstrations", 0), f"{where} n_demonstrations"),
        joint_state=_number(entry.get("joint_state", 0.0), f"{where} joint_state"),
    )


def _articulation(art: dict, where: str) -> Articulation:
    where = f"{where} articulation"
    return Articulation(
        type=_string(_required(art, "type", where), f"{where} type"),
        axis_point=_numbers(_required(art, "axis_point", where), f"{where} axis_point", 3),
        axis_direction=_numbers(_required(art, "axis_direction", where), f"{where} axis_direction", 3),
        range=_number(_required(art, "range", where), f"{where} range"),
        residual=_number(_required(art, "residual", where), f"{where} residual"),
    )


def _trajectory(traj: dict, where: str, array: ArrayReader) -> Trajectory:
    what = f"{where} trajectory"
    keys = {k: _string(_required(traj, k, what), f"{what} {k}") for k in ("t", "poses", "quality")}
    return Trajectory(t=array(keys["t"], what), poses=array(keys["poses"], what), quality=array(keys["quality"], what))


def _parents(structure: dict) -> dict[str, str]:
    parents: dict[str, str] = {}
    for i, edge in enumerate(_list(structure, "edges")):
        edge = _object(edge, f"edges[{i}]")
        el = check_node_id(_required(edge, "element", f"edges[{i}]"))
        ob = check_node_id(_required(edge, "object", f"edges[{i}]"))
        if el in parents:
            raise GraphError(f"element {el!r} has more than one edge (one parent per element)")
        parents[el] = ob
    return parents


# Meta keys that ArtiSG reads back from a loaded memory, and the JSON type each must have unless null or absent.
_META_TYPES = {"scan_source": dict, "anchor": dict, "feature_encoder": str, "image_encoder": str,
               "selected_frames": dict}
# Keys read inside meta["scan_source"] (by `artisg open`), and their types unless null or absent.
_SCAN_SOURCE_TYPES = {"scene": str, "seed": int}


def _meta(structure: dict) -> dict:
    meta = _object(structure.get("meta", {}), "meta")
    for key, kind in _META_TYPES.items():
        value = meta.get(key)
        if value is not None and type(value) is not kind:
            raise GraphError(f"meta {key!r} must be {_JSON_TYPE_NAMES[kind]} or null, got {brief(value)}")
    source = meta.get("scan_source") or {}
    for key, kind in _SCAN_SOURCE_TYPES.items():
        value = source.get(key)
        if value is not None and type(value) is not kind:
            raise GraphError(f"meta scan_source {key!r} must be {_JSON_TYPE_NAMES[kind]} or null, got {brief(value)}")
    for key, frames in (meta.get("selected_frames") or {}).items():
        if not isinstance(frames, list) or any(type(k) is not int for k in frames):
            raise GraphError(f"meta selected_frames {brief(key)} must be a list of integer frame indices, "
                             f"got {brief(frames)}")
    anchor = meta.get("anchor") or {}
    if "T_world_anchor" in anchor:
        _numbers(anchor["T_world_anchor"], "meta anchor T_world_anchor (a row-major 4x4)", 16)
    return meta


def _list(structure: dict, key: str) -> list:
    value = structure.get(key)
    if not isinstance(value, list):
        raise GraphError(f"{key!r} must be a JSON list, got {brief(value)}")
    return value


def _object(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise GraphError(f"{where} must be a JSON object, got {brief(value)}")
    return value


def _required(entry: dict, key: str, where: str):
    if key not in entry:
        raise GraphError(f"malformed structure: {where} has no {key!r}")
    return entry[key]


def _string(value, where: str) -> str:
    if not isinstance(value, str):
        raise GraphError(f"{where} must be a string, got {brief(value)}")
    return value


def _integer(value, where: str) -> int:
    if type(value) is not int:
        raise GraphError(f"{where} must be an integer, got {brief(value)}")
    return value


def _number(value, where: str) -> float:
    if type(value) not in (int, float) or not math.isfinite(value):
        raise GraphError(f"{where} must be a finite number, got {brief(value)}")
    return float(value)


def _numbers(value, where: str, length: int) -> list[float]:
    if not isinstance(value, list) or len(value) != length:
        raise GraphError(f"{where} must be a list of {length} numbers, got {brief(value)}")
    return [_number(v, where) for v in value]


def _json_type(value) -> str:
    return _JSON_TYPE_NAMES.get(type(value), type(value).__name__)


def _describe(exc: BaseException) -> str:
    """A library exception as one short line."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= _MAX_DETAIL_CHARS else text[:_MAX_DETAIL_CHARS] + "..."
