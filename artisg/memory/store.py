"""The versioned on-disk format of the scene-graph memory: save atomically, load with validation.

A memory file is one NumPy ``.npz`` archive (a zip) that needs no pickle:

- member ``graph.json``: the structure as UTF-8 JSON (format name, version, nodes,
  edges, articulations, metadata), stored as a uint8 array;
- one array member per point cloud, feature vector and trajectory, named in the JSON.

The full format is documented in docs/memory_format.md.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from artisg.atomic import atomic_write
from artisg.errors import GraphError, MemoryFileError
from artisg.memory.articulation import Articulation, Trajectory
from artisg.memory.nodes import ElementNode, ObjectNode
from artisg.memory.scene_graph import SceneGraph
from artisg.transforms import QUAT_ORDER

FORMAT_NAME = "artisg-graph"
FORMAT_VERSION = 1
_STRUCTURE_KEY = "graph.json"


def save_graph(graph: SceneGraph, path: str | os.PathLike) -> Path:
    """Validate ``graph`` and write it to ``path`` atomically.

    The archive is written to a temporary file beside ``path`` and moved over it with
    ``os.replace`` only once complete, so a crash during the save leaves the previous
    file intact and no partial file behind.

    Returns:
        The path written.
    """
    path = Path(path)
    graph.validate()
    structure, arrays = _to_structure(graph)
    arrays[_STRUCTURE_KEY] = np.frombuffer(
        json.dumps(structure, allow_nan=False, indent=1).encode("utf-8"), dtype=np.uint8
    )
    if not path.parent.is_dir():
        raise MemoryFileError(path, f"folder {path.parent} does not exist")
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
    return path


def load_graph(path: str | os.PathLike) -> SceneGraph:
    """Load and validate a memory file.

    Raises:
        MemoryFileError: naming the file and the problem, if it is missing, not an ArtiSG
            memory file, corrupt or truncated, of another version, or inconsistent
            (dangling edge, NaN axis, zero-length direction, bad array shape...).
    """
    path = Path(path)
    if not path.is_file():
        raise MemoryFileError(path, "no such memory file")
    try:
        archive = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise MemoryFileError(path, f"not a readable memory file (corrupt or truncated: {exc})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise MemoryFileError(path, "not a memory archive (a bare .npy array, expected an .npz archive)")
    with archive:
        try:
            members = set(archive.files)
            if _STRUCTURE_KEY not in members:
                raise MemoryFileError(path, f"no {_STRUCTURE_KEY} member: not an ArtiSG memory file")
            structure = _read_structure(path, archive[_STRUCTURE_KEY])
            _check_header(path, structure)

            def array(key, name):
                if not isinstance(key, str) or key not in members:
                    raise MemoryFileError(path, f"{name}: array {key!r} is missing from the archive")
                try:
                    return archive[key]
                except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
                    raise MemoryFileError(path, f"{name}: array {key!r} is corrupt ({exc})") from None

            return _from_structure(structure, array)
        except (GraphError, KeyError, TypeError, AttributeError) as exc:
            problem = exc.args[0] if isinstance(exc, GraphError) else f"malformed structure ({type(exc).__name__}: {exc})"
            raise MemoryFileError(path, f"inconsistent memory: {problem}") from None
        except (zipfile.BadZipFile, EOFError, OSError) as exc:
            raise MemoryFileError(path, f"corrupt or truncated archive ({exc})") from None


def _read_structure(path: Path, raw: np.ndarray) -> dict:
    try:
        structure = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MemoryFileError(path, f"{_STRUCTURE_KEY} is not valid JSON ({exc})") from None
    if not isinstance(structure, dict):
        raise MemoryFileError(path, f"{_STRUCTURE_KEY} must hold a JSON object")
    return structure


def _check_header(path: Path, structure: dict) -> None:
    if structure.get("format") != FORMAT_NAME:
        raise MemoryFileError(path, f"format is {structure.get('format')!r}, expected {FORMAT_NAME!r}")
    version = structure.get("version")
    if version != FORMAT_VERSION:
        raise MemoryFileError(
            path, f"format version {version!r} is not supported (this ArtiSG reads version {FORMAT_VERSION})"
        )
    if structure.get("quaternion_order") != QUAT_ORDER:
        raise MemoryFileError(
            path, f"quaternion order {structure.get('quaternion_order')!r} is not supported (expected {QUAT_ORDER!r})"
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
    }
    return structure, arrays


def _from_structure(structure: dict, array) -> SceneGraph:
    meta = structure.get("meta", {})
    if not isinstance(meta, dict):
        raise GraphError("meta must be a JSON object")
    graph = SceneGraph(meta=meta)
    for entry in _list(structure, "objects"):
        graph.add_object(
            ObjectNode(
                id=entry["id"],
                label=entry["label"],
                feature=array(entry["feature"], f"object {entry['id']} feature"),
                points=array(entry["points"], f"object {entry['id']} points"),
            )
        )
    parents: dict[str, str] = {}
    for edge in _list(structure, "edges"):
        el, ob = edge["element"], edge["object"]
        if el in parents:
            raise GraphError(f"element {el!r} has more than one edge (one parent per element)")
        parents[el] = ob
    element_ids = set()
    for entry in _list(structure, "elements"):
        eid = entry["id"]
        element_ids.add(eid)
        if eid not in parents:
            raise GraphError(f"element {eid!r} has no edge to a parent object")
        if parents[eid] not in graph.objects:
            raise GraphError(f"dangling edge: element {eid!r} -> missing object {parents[eid]!r}")
        art = entry.get("articulation")
        traj = entry.get("trajectory")
        graph.add_element(
            ElementNode(
                id=eid,
                label=entry["label"],
                parent_id=parents[eid],
                feature=array(entry["feature"], f"element {eid} feature"),
                points=array(entry["points"], f"element {eid} points"),
                articulation=None if art is None else Articulation(
                    type=art["type"],
                    axis_point=art["axis_point"],
                    axis_direction=art["axis_direction"],
                    range=art["range"],
                    residual=art["residual"],
                ),
                trajectory=None if traj is None else Trajectory(
                    t=array(traj["t"], f"element {eid} trajectory"),
                    poses=array(traj["poses"], f"element {eid} trajectory"),
                    quality=array(traj["quality"], f"element {eid} trajectory"),
                ),
                source=entry.get("source", "seen"),
                n_demonstrations=entry.get("n_demonstrations", 0),
            )
        )
    extra = set(parents) - element_ids
    if extra:
        raise GraphError(f"dangling edge: missing element(s) {sorted(extra)}")
    return graph.validate()


def _list(structure: dict, key: str) -> list:
    value = structure.get(key)
    if not isinstance(value, list):
        raise GraphError(f"{key!r} must be a JSON list")
    return value
