"""The ArUco tracking sphere: rhombicuboctahedron geometry, its marker layout, and 2D-3D correspondences.

Sphere frame: origin at the polyhedron centre; the six axis-aligned square faces
have outward normals +-x, +-y, +-z. Faces (and marker ids, in this order):
6 axis squares, 12 edge squares (normals (+-1, +-1, 0)/sqrt2 and permutations),
8 triangles (normals (+-1, +-1, +-1)/sqrt3).

Marker corners follow cv2.aruco's order: top-left, top-right, bottom-right,
bottom-left as seen looking at the face from outside, so that
``(c1 - c0) x (c3 - c0)`` points into the sphere. A marker's "up" on a square
face is the sphere's +z projected onto the face (+y for the +-z faces); on a
triangle it points from the base edge to the vertex with the largest |z|, and
the marker sits on that base edge, as large as the margin allows.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import cv2
import numpy as np

from artisg.errors import RobotModelError
from artisg.strict_json import JSONRefused, brief, loads_strict
from robots.corner_refinement import refine_corners

FaceKind = Literal["square", "triangle"]
CORNER_ORDER: tuple[str, ...] = ("top_left", "top_right", "bottom_right", "bottom_left")
LAYOUT_FORMAT = "artisg.marker_layout"
LAYOUT_VERSION = 1
DEFAULT_LAYOUT_PATH = Path(__file__).with_name("data") / "umi_sphere_layout.json"

# Tolerance on | |n| - 1 | for a stored face normal.
NORMAL_NORM_TOL = 1e-3
# The layout file is ~6 kB for 26 markers; even a 1000-marker dictionary's layout stays under 1 MiB.
MAX_LAYOUT_BYTES = 4 * 2**20
# No layout field needs an integer of more than a few digits (int() of a long digit string is quadratic).
MAX_JSON_INT_DIGITS = 1000
# A layout nests 4 levels deep; deeper is no layout, and only exhausts the stack.
MAX_JSON_DEPTH = 32
# A hand-held tracking object fits in a 1 m ball about its origin; larger coordinates mean mm or another frame [m].
MAX_CORNER_COORD_M = 1.0
# No printed ArUco marker is under 1 mm a side; shorter edges are coincident corners [m].
MIN_MARKER_SIDE_M = 1e-3
# A printed marker's corners are right angles; a corner sine under 0.5 (angle outside 30..150 deg) is no square.
MIN_CORNER_SINE = 0.5
# A stored normal this far [deg] from the normal of its marker's corners belongs to another face.
MAX_NORMAL_TILT_DEG = 10.0
# A printed marker is flat: corners further than this fraction of its side off their mean plane are not one marker.
MAX_MARKER_FLATNESS = 0.1
# The free-text "frame" note of a layout file [characters].
MAX_NOTE_CHARS = 200
_LAYOUT_KEYS: tuple[str, ...] = ("format", "version", "frame", "units", "dictionary", "corner_order", "markers")
_OPTIONAL_LAYOUT_KEYS: tuple[str, ...] = ("frame",)
_MARKER_KEYS: tuple[str, ...] = ("id", "corners", "normal")
# Vertices within this distance [m] of a face's support plane belong to the face.
_FACE_PLANE_TOL = 1e-9
# A normal this close to unit length is taken as stored, not renormalised.
_UNIT_EXACT_TOL = 1e-12


class MarkerLayoutError(RobotModelError):
    """A marker layout (usually its JSON file) is missing or invalid; the message names the file."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


# The names aruco_dictionary accepts: cv2.aruco's predefined DICT_* constants.
ARUCO_DICTIONARIES: tuple[str, ...] = tuple(
    sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int))
)


def aruco_dictionary(name: str):
    """The predefined cv2.aruco dictionary called ``name`` (one of ARUCO_DICTIONARIES, e.g. "DICT_4X4_50")."""
    if not isinstance(name, str) or name not in ARUCO_DICTIONARIES:
        raise RobotModelError(f"unknown ArUco dictionary {brief(name)}; choose one of {', '.join(ARUCO_DICTIONARIES)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@dataclass(frozen=True)
class SphereDesign:
    """The printed sphere: size, marker margins and dictionary.

    Attributes:
        edge_length: polyhedron edge [m]; the sphere is edge*(1+sqrt2) across opposite faces.
        square_margin: white border between a square face's edge and its marker [m].
        triangle_margin: white border between a triangle face's edges and its marker [m].
        dictionary: cv2.aruco predefined dictionary name.
        first_id: marker id of face 0; faces carry ids first_id .. first_id+25.
    """

    edge_length: float = 0.038
    square_margin: float = 0.004
    triangle_margin: float = 0.002
    dictionary: str = "DICT_4X4_50"
    first_id: int = 0

    def __post_init__(self):
        if not (np.isfinite(self.edge_length) and self.edge_length > 0):
            raise RobotModelError(f"sphere edge_length must be > 0 [m], got {self.edge_length}")
        if not 0 <= self.square_margin < self.edge_length / 2:
            raise RobotModelError(
                f"square_margin must be in [0, {self.edge_length / 2}) [m], got {self.square_margin}"
            )
        if not 0 <= self.triangle_margin < self.edge_length * np.sqrt(3) / 6:
            raise RobotModelError(
                f"triangle_margin must be in [0, {self.edge_length * np.sqrt(3) / 6:.4f}) [m], "
                f"got {self.triangle_margin}"
            )
        n_markers = aruco_dictionary(self.dictionary).bytesList.shape[0]
        if not 0 <= self.first_id <= n_markers - 26:
            raise RobotModelError(
                f"first_id must be in [0, {n_markers - 26}] for {self.dictionary} ({n_markers} markers), "
                f"got {self.first_id}"
            )

    @property
    def across_faces(self) -> float:
        """Distance between opposite square faces [m]."""
        return self.edge_length * (1.0 + np.sqrt(2.0))

    @property
    def circumradius(self) -> float:
        """Centre-to-vertex distance [m]."""
        return 0.5 * self.edge_length * np.sqrt(5.0 + 2.0 * np.sqrt(2.0))

    @property
    def square_marker_side(self) -> float:
        """Side of the black square of a square-face marker [m]."""
        return self.edge_length - 2.0 * self.square_margin

    @property
    def triangle_marker_side(self) -> float:
        """Side of the black square of a triangle-face marker [m].

        The square stands on the base edge at distance margin; its top corners are
        at distance margin from the two slanted edges.
        """
        s3 = np.sqrt(3.0)
        return (s3 * self.edge_length / 2.0 - 3.0 * self.triangle_margin) / (1.0 + s3 / 2.0)


DEFAULT_DESIGN = SphereDesign()


@dataclass(frozen=True)
class SphereFace:
    """One face of the polyhedron in the sphere frame.

    Attributes:
        kind: "square" or "triangle".
        vertices_sphere: corners [m], shape (4, 3) or (3, 3), counter-clockwise seen from outside.
        normal_sphere: outward unit normal, shape (3,).
    """

    kind: FaceKind
    vertices_sphere: np.ndarray
    normal_sphere: np.ndarray


def _face_normals() -> list[tuple[FaceKind, np.ndarray]]:
    out: list[tuple[FaceKind, np.ndarray]] = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            out.append(("square", n))
    for zero_axis in (2, 1, 0):
        for s1 in (1.0, -1.0):
            for s2 in (1.0, -1.0):
                n = np.zeros(3)
                a, b = [k for k in range(3) if k != zero_axis]
                n[a], n[b] = s1, s2
                out.append(("square", n / np.sqrt(2.0)))
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            for sz in (1.0, -1.0):
                out.append(("triangle", np.array([sx, sy, sz]) / np.sqrt(3.0)))
    return out


def rhombicuboctahedron_vertices(edge_length: float) -> np.ndarray:
    """The 24 vertices [m], shape (24, 3): all permutations of (+-1, +-1, +-(1+sqrt2)) * edge/2."""
    big = 1.0 + np.sqrt(2.0)
    verts = []
    for big_axis in range(3):
        for s0 in (1.0, -1.0):
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    v = np.array([s0, s1, s2])
                    v[big_axis] *= big
                    verts.append(v)
    return 0.5 * edge_length * np.array(verts)


def rhombicuboctahedron_faces(edge_length: float) -> tuple[SphereFace, ...]:
    """The 26 faces in marker order (6 axis squares, 12 edge squares, 8 triangles)."""
    verts = rhombicuboctahedron_vertices(edge_length)
    faces = []
    for kind, n in _face_normals():
        support = verts @ n
        on_face = verts[support > support.max() - _FACE_PLANE_TOL * max(edge_length, 1.0)]
        expected = 4 if kind == "square" else 3
        if len(on_face) != expected:  # cannot happen for a valid edge_length; guards the construction
            raise RobotModelError(f"face {n.tolist()} has {len(on_face)} vertices, expected {expected}")
        centre = on_face.mean(axis=0)
        e1 = on_face[0] - centre
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        angles = np.arctan2((on_face - centre) @ e2, (on_face - centre) @ e1)
        faces.append(SphereFace(kind, on_face[np.argsort(angles)], n))
    return tuple(faces)


def _marker_frame(face: SphereFace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marker centre [m] and in-plane unit axes (right, up) of a face's marker, seen from outside."""
    n = face.normal_sphere
    v = face.vertices_sphere
    if face.kind == "square":
        ref = np.array([0.0, 1.0, 0.0]) if abs(n[2]) > 0.99 else np.array([0.0, 0.0, 1.0])
        up = ref - (ref @ n) * n
        up /= np.linalg.norm(up)
        return v.mean(axis=0), np.cross(up, n), up
    apex_i = int(np.argmax(np.abs(v[:, 2])))
    base_mid = np.delete(v, apex_i, axis=0).mean(axis=0)
    up = v[apex_i] - base_mid
    up /= np.linalg.norm(up)
    return base_mid, np.cross(up, n), up


@dataclass(frozen=True)
class MarkerLayout:
    """Where every marker sits on the sphere: the data a pose solver needs.

    Attributes:
        dictionary: cv2.aruco predefined dictionary name.
        ids: marker ids, shape (N,), unique.
        corners_sphere: marker corners in the sphere frame [m], shape (N, 4, 3), in
            cv2.aruco order (top-left, top-right, bottom-right, bottom-left seen from outside).
        normals_sphere: outward unit face normals, shape (N, 3).
    """

    dictionary: str
    ids: np.ndarray
    corners_sphere: np.ndarray
    normals_sphere: np.ndarray

    def __post_init__(self):
        for name in ("ids", "corners_sphere", "normals_sphere"):
            a = np.array(getattr(self, name), dtype=int if name == "ids" else float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_row", {int(i): k for k, i in enumerate(self.ids)})

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, MarkerLayout)
            and self.dictionary == other.dictionary
            and np.array_equal(self.ids, other.ids)
            and np.array_equal(self.corners_sphere, other.corners_sphere)
            and np.array_equal(self.normals_sphere, other.normals_sphere)
        )

    __hash__ = None

    def __contains__(self, marker_id) -> bool:
        return int(marker_id) in self._row

    def corners_of(self, marker_id: int) -> np.ndarray:
        """Corners of one marker in the sphere frame [m], shape (4, 3)."""
        if int(marker_id) not in self._row:
            raise RobotModelError(f"marker id {marker_id} is not in the layout (ids {self.ids.tolist()})")
        return self.corners_sphere[self._row[int(marker_id)]]

    def marker_sides(self) -> np.ndarray:
        """Mean edge length of every marker [m], shape (N,)."""
        c = self.corners_sphere
        return np.linalg.norm(c - np.roll(c, -1, axis=1), axis=2).mean(axis=1)


def generate_layout(design: SphereDesign = DEFAULT_DESIGN) -> MarkerLayout:
    """The nominal layout of a sphere printed to ``design``."""
    corners, normals = [], []
    for face in rhombicuboctahedron_faces(design.edge_length):
        anchor, right, up = _marker_frame(face)
        if face.kind == "square":
            centre, h = anchor, design.square_marker_side / 2.0
        else:
            h = design.triangle_marker_side / 2.0
            centre = anchor + up * (design.triangle_margin + h)
        corners.append(
            [centre + h * (-right + up), centre + h * (right + up), centre + h * (right - up), centre + h * (-right - up)]
        )
        normals.append(face.normal_sphere)
    ids = np.arange(design.first_id, design.first_id + len(corners))
    return MarkerLayout(design.dictionary, ids, np.array(corners), np.array(normals))


def layout_to_dict(layout: MarkerLayout) -> dict:
    """A JSON-ready dict of the layout (metres, sphere frame)."""
    return {
        "format": LAYOUT_FORMAT,
        "version": LAYOUT_VERSION,
        "frame": "sphere (origin at the polyhedron centre)",
        "units": "m",
        "dictionary": layout.dictionary,
        "corner_order": list(CORNER_ORDER),
        "markers": [
            {
                "id": int(i),
                "corners": layout.corners_sphere[k].tolist(),
                "normal": layout.normals_sphere[k].tolist(),
            }
            for k, i in enumerate(layout.ids)
        ],
    }


def save_layout(layout: MarkerLayout, path: str | Path) -> None:
    """Write ``layout`` as JSON to ``path``, one marker a line.

    Raises MarkerLayoutError, writing nothing, if the file would not pass `load_layout`.
    """
    doc = layout_to_dict(layout)
    try:
        _layout_from_doc(path, doc)
    except MarkerLayoutError as e:
        raise MarkerLayoutError(path, f"refusing to write a layout that load_layout would refuse: {e.problem}") from None
    markers = doc.pop("markers")
    head = json.dumps(doc, indent=1, allow_nan=False)[:-2]  # drop the closing "\n}"
    body = ",\n".join("  " + json.dumps(m, allow_nan=False) for m in markers)
    Path(path).write_text(f'{head},\n "markers": [\n{body}\n ]\n}}\n')


def load_layout(path: str | Path = DEFAULT_LAYOUT_PATH) -> MarkerLayout:
    """Read and validate a layout JSON file (e.g. a calibration of a real print).

    The file (a symlink is followed) must be a regular file of at most MAX_LAYOUT_BYTES of UTF-8 JSON without
    duplicate keys or NaN/Infinity; every field is checked for its type, range and shape, unknown keys are refused.

    Raises:
        MarkerLayoutError: naming the file, the field, the value and what is allowed.
    """
    try:
        path = Path(path)
    except TypeError:
        raise MarkerLayoutError(brief(path), "a layout path must be a str or os.PathLike") from None
    return _layout_from_doc(path, _parse_json(path, _read_bytes(path)))


def _read_bytes(path: Path) -> bytes:
    """The file's bytes: a regular file (after symlinks) of at most MAX_LAYOUT_BYTES."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # O_NONBLOCK: a FIFO must not hang the open
    except FileNotFoundError:
        raise MarkerLayoutError(path, "file not found") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL in the path
        raise MarkerLayoutError(path, f"cannot open ({e})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise MarkerLayoutError(path, "not a regular file; a layout must be a JSON file")
        if st.st_size > MAX_LAYOUT_BYTES:
            raise MarkerLayoutError(path, f"file is {st.st_size} bytes; a layout has at most {MAX_LAYOUT_BYTES}")
        with os.fdopen(fd, "rb", closefd=False) as f:
            raw = f.read(MAX_LAYOUT_BYTES + 1)  # a file growing after fstat is still capped
    except OSError as e:
        raise MarkerLayoutError(path, f"cannot read ({e})") from None
    finally:
        os.close(fd)
    if len(raw) > MAX_LAYOUT_BYTES:
        raise MarkerLayoutError(path, f"file is over {MAX_LAYOUT_BYTES} bytes, the most a layout has")
    return raw


def _parse_json(path: Path, raw: bytes):
    """Strict JSON (artisg.strict_json): not UTF-8, duplicate keys, NaN/Infinity, long integers, deep nesting refused."""
    try:
        return loads_strict(raw, max_depth=MAX_JSON_DEPTH, max_int_digits=MAX_JSON_INT_DIGITS,
                            allow_lone_surrogates=True)
    except JSONRefused as e:
        raise MarkerLayoutError(path, str(e)) from None


def _check_keys(path, where: str, obj, allowed: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    """``obj`` is a dict whose keys are all in ``allowed``, and all of them but ``optional`` present."""
    if not isinstance(obj, dict):
        raise MarkerLayoutError(path, f"{where} must be a JSON object with keys {', '.join(allowed)}, got {brief(obj)}")
    unknown = [k for k in obj if k not in allowed]
    if unknown:
        raise MarkerLayoutError(path, f"{where}: unknown key {brief(unknown[0])}; allowed: {', '.join(allowed)}")
    missing = [k for k in allowed if k not in obj and k not in optional]
    if missing:
        raise MarkerLayoutError(path, f"{where}: missing key {missing[0]!r}; required: "
                                      f"{', '.join(k for k in allowed if k not in optional)}")


def _number(path, where: str, value, bound: float) -> float:
    """A JSON number (not a bool, not a string) in [-bound, bound], as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MarkerLayoutError(path, f"{where} must be a number, got {brief(value)}")
    if not -bound <= value <= bound:  # also refuses NaN; an int is compared exactly, never overflowing a float
        raise MarkerLayoutError(path, f"{where} must be a finite number in [-{bound}, {bound}], got {brief(value)}")
    return float(value)


def _numbers(path, where: str, value, n: int, bound: float) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise MarkerLayoutError(path, f"{where} must be a list of {n} numbers, got {brief(value)}")
    return [_number(path, f"{where}[{i}]", x, bound) for i, x in enumerate(value)]


def _layout_from_doc(path, doc) -> MarkerLayout:
    """Check a parsed layout document field by field (see `layout_to_dict`)."""
    _check_keys(path, "layout", doc, _LAYOUT_KEYS, _OPTIONAL_LAYOUT_KEYS)
    if not isinstance(doc["format"], str) or doc["format"] != LAYOUT_FORMAT:
        raise MarkerLayoutError(path, f"not a marker layout: format must be {LAYOUT_FORMAT!r}, got {brief(doc['format'])}")
    version = doc["version"]
    if type(version) is not int or version != LAYOUT_VERSION:  # type(): True == 1 and 1.0 == 1
        raise MarkerLayoutError(path, f"layout version {brief(version)} is not supported (expected {LAYOUT_VERSION})")
    frame = doc.get("frame", "")
    if not isinstance(frame, str) or len(frame) > MAX_NOTE_CHARS:
        raise MarkerLayoutError(path, f"frame must be a note of at most {MAX_NOTE_CHARS} characters, got {brief(frame)}")
    if not isinstance(doc["units"], str) or doc["units"] != "m":
        raise MarkerLayoutError(path, f"units must be 'm', got {brief(doc['units'])}")
    if not isinstance(doc["corner_order"], list) or doc["corner_order"] != list(CORNER_ORDER):
        raise MarkerLayoutError(path, f"corner_order must be {list(CORNER_ORDER)}, got {brief(doc['corner_order'])}")
    dictionary = doc["dictionary"]
    try:
        n_dict = aruco_dictionary(dictionary).bytesList.shape[0]
    except RobotModelError as e:
        raise MarkerLayoutError(path, f"dictionary: {e}") from None
    return _check_markers(path, doc["markers"], dictionary, n_dict)


def _check_markers(path, markers, dictionary: str, n_dict: int) -> MarkerLayout:
    if not isinstance(markers, list) or not 1 <= len(markers) <= n_dict:
        raise MarkerLayoutError(
            path, f"markers must be a list of 1 to {n_dict} markers (the size of {dictionary}), got {brief(markers)}"
        )
    ids, corners, normals = [], [], []
    for k, m in enumerate(markers):
        _check_keys(path, f"markers[{k}]", m, _MARKER_KEYS)
        mid = m["id"]
        if type(mid) is not int or not 0 <= mid < n_dict:
            raise MarkerLayoutError(path, f"marker #{k}: id {brief(mid)} is not an integer in [0, {n_dict}) of {dictionary}")
        where = f"marker id {mid}: corners/normal:"
        if not isinstance(m["corners"], list) or len(m["corners"]) != 4:
            raise MarkerLayoutError(path, f"{where} corners must be a list of 4 corners [x, y, z], got {brief(m['corners'])}")
        c = np.array([_numbers(path, f"{where} corners[{j}]", p, 3, MAX_CORNER_COORD_M) for j, p in enumerate(m["corners"])])
        n = np.array(_numbers(path, f"{where} normal", m["normal"], 3, 1.0 + NORMAL_NORM_TOL))
        _check_marker_geometry(path, mid, c, n)
        ids.append(mid)
        corners.append(c)
        norm = np.linalg.norm(n)
        normals.append(n if abs(norm - 1.0) < _UNIT_EXACT_TOL else n / norm)  # keep stored unit normals bit-exact
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise MarkerLayoutError(path, f"duplicate marker ids {dup}")
    return MarkerLayout(dictionary, np.array(ids), np.array(corners), np.array(normals))


def _check_marker_geometry(path, mid: int, c: np.ndarray, n: np.ndarray) -> None:
    """Corners c [m], shape (4, 3), make a flat, square-ish marker turning clockwise about the unit normal n, shape (3,)."""
    norm = float(np.linalg.norm(n))
    if abs(norm - 1.0) > NORMAL_NORM_TOL:
        raise MarkerLayoutError(path, f"marker id {mid}: normal {n.tolist()} has length {norm:.6g}, "
                                      f"not 1 (within {NORMAL_NORM_TOL})")
    n = n / norm
    edges = np.roll(c, -1, axis=0) - c
    sides = np.linalg.norm(edges, axis=1)
    if sides.min() < MIN_MARKER_SIDE_M:
        j = int(np.argmin(sides))
        raise MarkerLayoutError(path, f"marker id {mid}: corners {j} and {(j + 1) % 4} are {sides[j]:.3g} m apart; "
                                      f"a marker side is at least {MIN_MARKER_SIDE_M} m")
    sines = np.cross(edges, np.roll(edges, -1, axis=0)) @ n / (sides * np.roll(sides, -1))
    if np.all(sines > 0):
        raise MarkerLayoutError(
            path,
            f"marker id {mid}: corners are not in the order {', '.join(CORNER_ORDER)} seen from outside "
            "(they turn the wrong way about the outward normal)",
        )
    if np.any(sines > -MIN_CORNER_SINE):
        k = int(np.argmax(sines))
        raise MarkerLayoutError(path, f"marker id {mid}: corner {(k + 1) % 4} is no square corner: the sine of its "
                                      f"angle (clockwise seen from outside) is {0.0 - sines[k]:.3g}, allowed at least "
                                      f"{MIN_CORNER_SINE} (30 to 150 deg)")
    plane = np.cross(c[3] - c[1], c[2] - c[0])  # outward normal of the corners' plane
    plane /= np.linalg.norm(plane)
    tilt = float(np.degrees(np.arccos(np.clip(plane @ n, -1.0, 1.0))))
    if tilt > MAX_NORMAL_TILT_DEG:
        raise MarkerLayoutError(path, f"marker id {mid}: normal {n.tolist()} is {tilt:.1f} deg off its corners' plane; "
                                      f"allowed at most {MAX_NORMAL_TILT_DEG} deg")
    off_plane = float(np.abs((c - c.mean(axis=0)) @ plane).max())
    if off_plane > MAX_MARKER_FLATNESS * sides.mean():
        raise MarkerLayoutError(path, f"marker id {mid}: a corner is {off_plane:.3g} m off the marker's plane; "
                                      f"allowed at most {MAX_MARKER_FLATNESS} of its side")


@dataclass(frozen=True)
class MarkerCorrespondences:
    """Matched 2D-3D points for a PnP solve; row 4k+j is corner j of marker ``marker_ids[k]``.

    Attributes:
        object_points_sphere: corner positions in the sphere frame [m], shape (4M, 3).
        image_points: detected corner pixels [px], shape (4M, 2).
        marker_ids: the matched marker ids, shape (M,).
    """

    object_points_sphere: np.ndarray
    image_points: np.ndarray
    marker_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.marker_ids)


def marker_correspondences(layout: MarkerLayout, ids, corners_image: Sequence) -> MarkerCorrespondences:
    """Pair detected markers with the layout's 3D corners.

    Args:
        layout: the sphere's marker layout.
        ids: detected ids as cv2.aruco returns them, shape (K, 1) or (K,), or None.
        corners_image: K corner arrays [px], each shape (1, 4, 2) or (4, 2), in cv2.aruco order.

    Ids not in the layout are ignored; an id detected more than once is ambiguous
    and dropped altogether.
    """
    ids_flat = np.zeros(0, dtype=int) if ids is None else np.asarray(ids, dtype=int).reshape(-1)
    if len(ids_flat) != len(corners_image):
        raise RobotModelError(f"got {len(ids_flat)} ids but {len(corners_image)} corner sets")
    counts = {int(i): int(np.sum(ids_flat == i)) for i in ids_flat}
    obj, img, matched = [], [], []
    for mid, c in zip(ids_flat, corners_image):
        if mid not in layout or counts[int(mid)] != 1:
            continue
        c = np.asarray(c, dtype=float).reshape(-1, 2)
        if c.shape != (4, 2):
            raise RobotModelError(f"marker {mid}: expected 4 corners, got shape {np.shape(c)}")
        obj.append(layout.corners_of(mid))
        img.append(c)
        matched.append(int(mid))
    return MarkerCorrespondences(
        np.array(obj, dtype=float).reshape(-1, 3),
        np.array(img, dtype=float).reshape(-1, 2),
        np.array(matched, dtype=int),
    )


# "edges": cv2.aruco without refinement, then robots.corner_refinement's edge-line fit.
REFINEMENTS: tuple[str, ...] = ("none", "subpix", "contour", "apriltag", "edges")
# cv2.aruco's CORNER_REFINE_APRILTAG reports corners with (0, 0) at the top-left edge of the
# image, not at the centre of the top-left pixel as the other methods and solvePnP do:
# measured +0.50 px on synthetic markers; uncorrected it costs ~0.4 mm at 0.6 m.
APRILTAG_CORNER_OFFSET_PX = 0.5


class SphereMarkerDetector:
    """Finds the layout's markers in an image and pairs their corners with the 3D layout.

    Corners come back in the pixel-centre convention of solvePnP whatever the refinement.
    Measured on rendered 640x480 views of the 9 cm sphere at 0.6 m (markers ~30 px wide),
    SQPNP + LM pose error, median: "apriltag" (default) 0.45 mm / 0.21 deg, "subpix"
    3.1 mm / 0.53 deg, "none" 4.7 mm / 0.45 deg. On the tracking test's rendered door sweep
    (tip error, 40 frames): "apriltag" 1.07 mm, "edges" 1.21 mm at a fifth of the time,
    "subpix" 3.5 mm, "none" 4.4 mm.
    """

    def __init__(self, layout: MarkerLayout, refinement: str = "apriltag"):
        if refinement not in REFINEMENTS:
            raise RobotModelError(f"unknown corner refinement {refinement!r}; choose one of {', '.join(REFINEMENTS)}")
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = {
            "none": cv2.aruco.CORNER_REFINE_NONE,
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
            "edges": cv2.aruco.CORNER_REFINE_NONE,
        }[refinement]
        self.layout = layout
        self.refinement = refinement
        self._offset = APRILTAG_CORNER_OFFSET_PX if refinement == "apriltag" else 0.0
        self._detector = cv2.aruco.ArucoDetector(aruco_dictionary(layout.dictionary), params)
        self._cells = int(aruco_dictionary(layout.dictionary).markerSize) + 2

    def detect(self, image: np.ndarray) -> MarkerCorrespondences:
        """Correspondences for one image: uint8 grey (H, W) or RGB (H, W, 3)."""
        img = np.asarray(image)
        if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
            raise RobotModelError(f"expected a uint8 grey (H, W) or RGB (H, W, 3) image, got {img.dtype} {img.shape}")
        grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(grey)
        if self.refinement == "edges":
            corners = refine_corners(grey, corners, self._cells) if len(corners) else []
        else:
            corners = [np.asarray(c, dtype=float) - self._offset for c in corners]
        return marker_correspondences(self.layout, ids, corners)


@dataclass(frozen=True)
class MarkerAtlas:
    """One texture image holding every face's marker, and each face's texture coordinates.

    Attributes:
        image: RGB texture, uint8, shape (H, W, 3); row 0 is the top of the image.
        face_uv: per face (marker order), texture coordinates of its vertices, shape (n, 2),
            as (x, y) fractions of the width/height measured from the image's top-left.
    """

    image: np.ndarray
    face_uv: tuple[np.ndarray, ...]


def marker_atlas(design: SphereDesign = DEFAULT_DESIGN, px_per_m: float = 4000.0, pad_px: int = 12) -> MarkerAtlas:
    """Draw every face of ``design`` (white, with its marker) into one texture atlas.

    The marker image is pasted on whole pixels; each face's texture coordinates are
    then derived from the layout (the marker's corners), so the rendered marker and
    the layout agree exactly. px_per_m: nominal print resolution [px/m].
    """
    dictionary = aruco_dictionary(design.dictionary)
    cells = dictionary.markerSize + 2
    layout = generate_layout(design)
    faces = rhombicuboctahedron_faces(design.edge_length)
    placements = []
    for k, face in enumerate(faces):
        c = layout.corners_sphere[k]
        side = np.linalg.norm(c[1] - c[0])
        right = (c[1] - c[0]) / side
        down = (c[3] - c[0]) / np.linalg.norm(c[3] - c[0])
        side_px = max(cells, int(round(side * px_per_m / cells)) * cells)
        scale = side_px / side  # [px/m], exact for this face
        uv = np.stack([(face.vertices_sphere - c[0]) @ right, (face.vertices_sphere - c[0]) @ down], axis=1) * scale
        placements.append((side_px, scale, uv))
    extent = np.array([p[2].max(axis=0) - p[2].min(axis=0) for p in placements])  # face bounding boxes [px]
    tile = int(np.ceil(extent.max())) + 2 * pad_px
    n_cols = int(np.ceil(np.sqrt(len(faces))))
    n_rows = int(np.ceil(len(faces) / n_cols))
    image = np.full((n_rows * tile, n_cols * tile), 255, dtype=np.uint8)
    face_uv = []
    for k, (side_px, scale, uv) in enumerate(placements):
        # marker top-left on a whole pixel, the face's bounding box centred in its tile
        offset = np.floor((tile - extent[k]) / 2.0 - uv.min(axis=0)).astype(int)
        x0 = (k % n_cols) * tile + int(offset[0])
        y0 = (k // n_cols) * tile + int(offset[1])
        image[y0 : y0 + side_px, x0 : x0 + side_px] = cv2.aruco.generateImageMarker(
            dictionary, int(layout.ids[k]), side_px, borderBits=1
        )
        face_uv.append((uv + [x0, y0]) / [image.shape[1], image.shape[0]])
    return MarkerAtlas(np.repeat(image[:, :, None], 3, axis=2), tuple(face_uv))


if __name__ == "__main__":  # regenerate the stored nominal layout: python -m robots.tracking_sphere
    save_layout(generate_layout(), DEFAULT_LAYOUT_PATH)
    print(f"wrote {DEFAULT_LAYOUT_PATH}")
