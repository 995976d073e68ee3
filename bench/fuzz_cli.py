"""CLI fuzz corpus (issue 18): seeded broken inputs for the artisg commands, each run in a subprocess and judged
by the command line's error contract (docs/cli.md). What it covers and how to run it: docs/fuzzing.md.

    python bench/fuzz_cli.py                        # the whole corpus (560 cases)
    python bench/fuzz_cli.py --category track --cases 120 --seed 3
    python bench/fuzz_cli.py --only memory-0042     # one case again (same --seed/--cases/--category)
    python bench/fuzz_cli.py --list                 # the cases, without running them

A case passes when: no 'Traceback' (nor 'Exception ignored', nor MemoryError) on stderr; the exit code is 0, 1
or 2 (129/130/143 for signals, 141 where stdout is a closed pipe); with exit 2 stderr is exactly one line that
starts with 'artisg' and holds no raw control characters; stderr is under 10 kB; it finished within its time
limit; a previous output the case put at --out is byte-identical after a failed command; no temporary junk
(hidden '.*.tmp' / '.*.old' entries, new folders) is left beside the outputs or in $TMPDIR; and a case that names
an expected exit code got it. Cases run one at a time, each with a fresh HOME, cwd, cache and TMPDIR, recording
off, and a 4 GiB address-space limit (so a zip bomb shows as MemoryError, not as a swapped machine).
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import io
import json
import os
import re
import resource
import select
import shlex
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import time
import unicodedata
import zlib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
COMMAND = "python bench/fuzz_cli.py"
DEFAULT_SEED = 0
DEFAULT_CASES = 560
DEFAULT_TIMEOUT_S = 60.0
ARG_TIMEOUT_S = 20.0  # a bad number must be refused before any work: well within this
FAST_FAIL_S = 10.0  # `open toaster`: an unknown target fails within a few seconds
MEMORY_LIMIT_BYTES = 4 << 30  # RLIMIT_AS of every case
FILE_SIZE_LIMIT_BYTES = 2 << 30  # RLIMIT_FSIZE: a runaway writer is stopped, not the disk filled
MAX_STDERR_BYTES = 10_000
OK_EXITS = frozenset({0, 1, 2})
SIGNAL_EXITS = frozenset({129, 130, 143})
PIPE_EXIT = 141  # 128 + SIGPIPE: accepted where stdout is a closed pipe
# The real tracks lie in shared/ beside the checkout (as in CI), as tests/test_real_tracks.py finds them.
DEFAULT_REAL_TRACKS = Path(os.environ.get("ARTISG_REAL_TRACKS", REPO.parent / "shared" / "data" / "real-tracks"))
EXAMPLE_SCENE = REPO / "artisg" / "sim" / "data" / "example_cabinet.xml"
BOMB_BYTES = 3_900_000_000  # a zip member that inflates to 3.9 GB (zip32 sizes; beyond the 4 GiB limit with Python)
NUL_LINE_BYTES = 5_000_000
DEEP = 100_000  # nesting depth of the deep-JSON cases

# Share of --cases per category (each category also gets at least one case per kind where --cases allows).
CATEGORIES = {"memory": 0.28, "track": 0.18, "scan": 0.14, "sidecar": 0.08, "saving": 0.12, "args": 0.20}


# ------------------------------------------------------------------------------------------------ the cases
@dataclass
class Prepared:
    """What a case's prepare() made: the argv after `artisg --no-record`, and what to check around the run."""

    argv: list
    protect: list = field(default_factory=list)  # previous outputs: byte-identical after a failed command
    watch: list = field(default_factory=list)  # folders where no temporary junk may be left
    devnodes: list = field(default_factory=list)  # device nodes that must still be the same device afterwards
    expect_exit: frozenset | None = None
    expect_nonzero: bool = False
    max_seconds: float | None = None
    timeout: float | None = None
    stdout: str = "capture"  # capture | devfull | closed | head1
    send_signal: tuple | None = None  # (signal number, delay [s])
    # A signal may come after the command published its output: then a complete new memory (it loads) is no loss.
    protect_allows_new_memory: bool = False
    skip: str = ""  # a reason not to run it
    note: str = ""  # what the case did to its input


@dataclass
class Case:
    id: str
    category: str
    kind: str
    prepare: Callable[[Path], Prepared]


@dataclass
class Result:
    case: Case
    command: str
    exit: int | None
    seconds: float
    stderr: str
    problems: list
    skipped: str = ""
    note: str = ""

    @property
    def ok(self) -> bool:
        return not self.problems


class Raw:
    """A JSON value written as this raw text (NaN, 1e400, a 5000-digit integer, 100k-deep nesting)."""

    def __init__(self, text: str):
        self.text = text


def dumps(value) -> str:
    """json.dumps that writes Raw values verbatim."""
    raws: list[str] = []

    def walk(v):
        if isinstance(v, Raw):
            raws.append(v.text)
            return f"@@RAW{len(raws) - 1}@@"
        if isinstance(v, dict):
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [walk(x) for x in v]
        return v

    text = json.dumps(walk(value))
    for i, raw in enumerate(raws):
        text = text.replace(f'"@@RAW{i}@@"', raw, 1)
    return text


NAN, INF, NEGINF = Raw("NaN"), Raw("1e400"), Raw("-1e400")
HUGE_INT = Raw("1" + "0" * 5000)  # more digits than Python's int() reads by default
DEEP_LIST = Raw("[" * DEEP + "]" * DEEP)
DEEP_DICT = Raw('{"a":' * DEEP + "1" + "}" * DEEP)


# -------------------------------------------------------------------------------------- zip and .npy helpers
@dataclass
class Member:
    name: str
    data: bytes = b""
    method: int = zipfile.ZIP_DEFLATED
    flags: int = 0
    raw: bytes | None = None  # the member's bytes as stored (already compressed); then crc and size are given
    crc: int | None = None
    size: int | None = None


def write_zip(path: Path, members: list[Member]) -> dict[str, tuple[int, int]]:
    """A zip file written by hand (so sizes, methods and flags can lie); returns each member's data span."""
    out, central, spans = bytearray(), bytearray(), {}
    for m in members:
        if m.raw is not None:
            raw = m.raw
        elif m.method == zipfile.ZIP_DEFLATED:
            c = zlib.compressobj(6, zlib.DEFLATED, -15)
            raw = c.compress(m.data) + c.flush()
        else:
            raw = m.data
        crc = zlib.crc32(m.data) if m.crc is None else m.crc
        size = len(m.data) if m.size is None else m.size
        name = m.name.encode("utf-8")
        offset = len(out)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, m.flags, m.method, 0, 0x21, crc, len(raw), size,
                           len(name), 0) + name
        spans[m.name] = (len(out), len(out) + len(raw))
        out += raw
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, m.flags, m.method, 0, 0x21, crc, len(raw),
                               size, len(name), 0, 0, 0, 0, 0, offset) + name
    cd_offset = len(out)
    out += central
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), cd_offset, 0)
    path.write_bytes(bytes(out))
    return spans


def npy_bytes(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=allow_pickle)
    return buf.getvalue()


def npy_header(descr: str, shape, fortran: bool = False, version=(1, 0), extra: str = "") -> bytes:
    """A .npy header claiming `descr` and `shape` (whatever data follows)."""
    body = "{'descr': %r, 'fortran_order': %s, 'shape': %s, %s}" % (descr, fortran, repr(tuple(shape)), extra)
    magic = b"\x93NUMPY" + bytes(version)
    width = 2 if version[0] == 1 else 4
    pad = (-(len(magic) + width + len(body) + 1)) % 64
    text = (body + " " * pad + "\n").encode("latin1")
    return magic + struct.pack("<H" if width == 2 else "<I", len(text)) + text


def deflate_bomb(head: bytes, chunk: bytes, count: int) -> tuple[bytes, int, int]:
    """Raw deflate data of `head` + `count` times `chunk`, built from one compressed block (fast: no 4 GB deflate).

    Returns (compressed bytes, crc32, uncompressed size)."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    again = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    assert block == again, "zlib gave two different blocks for one chunk after a full flush"
    data = first + block * count + c.flush()
    crc = zlib.crc32(head)
    for _ in range(count):
        crc = zlib.crc32(chunk, crc)
    return data, crc, len(head) + count * len(chunk)


# --------------------------------------------------------------------------------------------- the context
class Context:
    """The base inputs every case mutates, made once per run in the work folder."""

    def __init__(self, work: Path, real_tracks: Path):
        self.work = work
        self.base = work / "base"
        self.base.mkdir(parents=True, exist_ok=True)
        self.real_tracks_dir = real_tracks
        self._graph = None
        self._scan = None
        self._bombs: dict = {}
        self._mknod: bool | None = None

    # -- memory file
    @property
    def graph(self) -> Path:
        if self._graph is None:
            self._graph = self.base / "graph.npz"
            make_base_graph(self._graph)
            with zipfile.ZipFile(self._graph) as z:
                self.members = {n: z.read(n) for n in z.namelist()}
            self.structure = json.loads(np.load(io.BytesIO(self.members["graph.json.npy"])).tobytes())
        return self._graph

    def graph_members(self) -> dict[str, bytes]:
        self.graph  # noqa: B018 - builds it
        return dict(self.members)

    def graph_structure(self) -> dict:
        self.graph  # noqa: B018
        return json.loads(json.dumps(self.structure))

    def bomb(self, kind: str) -> Member:
        if kind not in self._bombs:
            if kind in ("graph.json", "spaces"):
                chunk = (b"\0" if kind == "graph.json" else b" ") * (1 << 20)
                count = BOMB_BYTES // len(chunk)
                head = npy_header("|u1", (count * len(chunk),))
                name = "graph.json.npy"
            else:  # a point cloud: float32 (N, 3)
                chunk = b"\0" * (3 << 20)
                count = BOMB_BYTES // len(chunk)
                head = npy_header("<f4", (count * len(chunk) // 12, 3))
                name = "o0.points.npy"
            data, crc, size = deflate_bomb(head, chunk, count)
            self._bombs[kind] = Member(name, raw=data, crc=crc, size=size)
        return self._bombs[kind]

    # -- scan folder
    @property
    def scan(self) -> Path:
        if self._scan is None:
            self._scan = self.base / "scan"
            make_base_scan(self._scan)
        return self._scan

    # -- tracks
    def real_tracks(self) -> list[Path]:
        d = self.real_tracks_dir
        if not d.is_dir():
            return []
        return sorted(p for p in d.rglob("*") if p.is_file() and p.suffix in (".txt", ".log")
                      and not p.name.upper().startswith(("LICENSE", "README")))

    def can_mknod(self) -> bool:
        """Whether this process may make a device node (a private copy of /dev/full, see full_node)."""
        if self._mknod is None:
            probe = self.base / "full-probe"
            try:
                os.mknod(probe, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
                self._mknod = True
                probe.unlink()
            except (OSError, AttributeError):
                self._mknod = False
        return self._mknod


def full_node(path: Path) -> None:
    """A private /dev/full (character device 1:7) at `path`. The corpus never names the real /dev/full as an
    --out: as root in a writable /dev, an atomic writer would replace the machine's /dev/full with a file."""
    os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 7))


def make_base_graph(path: Path) -> None:
    """A small valid memory (two objects, three elements, two trajectories), embedded with the hashing encoder.
    Its scan_source names pantry seed 3, so an `open` of the default kitchen refuses a file that loads."""
    from artisg.features import embed_graph, get_encoder
    from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, Trajectory, save_graph

    rng = np.random.default_rng(0)
    g = SceneGraph(meta={"scene": "pantry", "seed": 3, "scan_source": {"scene": "pantry", "seed": 3}})
    g.add_object(ObjectNode("cabinet_0", "cabinet", rng.normal(size=8), rng.normal(size=(50, 3))))
    g.add_object(ObjectNode("microwave_0", "microwave", rng.normal(size=8), rng.normal(size=(40, 3))))
    n = 30
    t = np.linspace(0.0, 3.0, n)
    angle = np.linspace(0.0, 1.2, n)
    poses = np.zeros((n, 7))
    poses[:, 0], poses[:, 1], poses[:, 2] = 0.4 * np.cos(angle), 0.4 * np.sin(angle), 0.9
    poses[:, 5], poses[:, 6] = np.sin(angle / 2), np.cos(angle / 2)
    traj = Trajectory(t, poses, rng.uniform(0.5, 1.0, n))
    g.add_element(ElementNode(
        "cabinet_0/handle_0", "handle", "cabinet_0", rng.normal(size=8), rng.normal(size=(12, 3)),
        articulation=Articulation("revolute", [0.0, 0.0, 0.9], [0, 0, 1.0], range=1.2, residual=0.002),
        trajectory=traj, n_demonstrations=1))
    g.add_element(ElementNode(
        "cabinet_0/handle_1", "handle", "cabinet_0", rng.normal(size=8), rng.normal(size=(8, 3)),
        articulation=Articulation("prismatic", [0.1, 0.2, 0.5], [1.0, 0, 0], range=0.3)))
    g.add_element(ElementNode(
        "microwave_0/edge_0", "edge", "microwave_0", rng.normal(size=8), trajectory=traj, source="interaction",
        n_demonstrations=2, articulation=Articulation("revolute", [1.0, 0.0, 0.9], [0, 0, -1.0], range=1.5)))
    embed_graph(g, get_encoder("hashing"))
    save_graph(g, path)


SCAN_W, SCAN_H = 160, 120


def make_base_scan(root: Path) -> None:
    """A tiny valid scan folder: three 160x120 frames of a box (instance 1, 'cabinet') before a wall; builds in ~1 s."""
    from artisg.scan import ScanWriter
    from robots.camera import PinholeIntrinsics

    K = PinholeIntrinsics(SCAN_W, SCAN_H, 120.0, 120.0, (SCAN_W - 1) / 2, (SCAN_H - 1) / 2)
    rng = np.random.default_rng(0)
    with ScanWriter(root, K, with_instances=True, source={"generator": "bench/fuzz_cli.py"}) as w:
        w.instance_labels = {1: "cabinet"}
        for i in range(3):
            depth = np.full((SCAN_H, SCAN_W), 2.0)
            inst = np.zeros((SCAN_H, SCAN_W), np.int32)
            depth[30:90, 40:120], inst[30:90, 40:120] = 1.2, 1
            T = np.eye(4)
            T[:3, 3] = [0.05 * i, 0, 0]
            w.add(rng.integers(0, 255, (SCAN_H, SCAN_W, 3), dtype=np.uint8), depth, T, 0.1 * i, instances=inst)


def synthetic_track(rng, n: int = 60, quats: bool = True) -> np.ndarray:
    """A revolute tip track (a 0.4 m radius arc), rows x y z [qx qy qz qw]."""
    angle = np.linspace(0.0, rng.uniform(0.6, 1.5), n)
    rows = np.zeros((n, 7))
    rows[:, 0], rows[:, 1], rows[:, 2] = 0.4 * np.cos(angle), 0.4 * np.sin(angle), 0.9
    rows[:, 5], rows[:, 6] = np.sin(angle / 2), np.cos(angle / 2)
    rows[:, :3] += rng.normal(0, 0.0005, (n, 3))
    return rows if quats else rows[:, :3]


def track_text(rows: np.ndarray) -> str:
    return "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in rows)


# ------------------------------------------------------------------------------------------------- helpers
def shown(value, limit: int = 60) -> str:
    """A short readable form of a mutation value (Raw text verbatim, cut)."""
    text = value.text if isinstance(value, Raw) else dumps(value) if isinstance(value, (list, dict)) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def _set_path(doc, path, value):
    """doc[path[0]][path[1]]... = value (path elements are keys or list indices)."""
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value


def _flip(data: bytes, rng, lo: int, hi: int, n: int) -> bytes:
    b = bytearray(data)
    for _ in range(n):
        i = int(rng.integers(lo, max(lo + 1, hi)))
        if i < len(b):
            b[i] ^= 1 << int(rng.integers(8)) if rng.random() < 0.5 else int(rng.integers(1, 256))
    return bytes(b)


def loads_as_graph(path: Path, timeout: float = 30.0) -> tuple[bool, object]:
    """Whether `path` loads as a memory (in a child with the memory limit), and its meta's scan_source."""
    code = ("import json,sys\nfrom artisg.memory import load_graph\ng=load_graph(sys.argv[1])\n"
            "print(json.dumps(g.meta.get('scan_source'), default=str))")
    try:
        p = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, timeout=timeout,
                           preexec_fn=_limits, cwd=path.parent)
    except subprocess.TimeoutExpired:
        return False, None
    if p.returncode != 0:
        return False, None
    try:
        return True, json.loads(p.stdout.decode().strip().splitlines()[-1])
    except (ValueError, IndexError):
        return True, None


# ---------------------------------------------------------------------------------------------- memory files
GRAPH_FIELD_MUTATIONS = {
    # (where, fields) -> wrong values; "E" is a random element, "O" a random object
    ("E", "n_demonstrations"): ["x", NAN, INF, 2.7, -1, True, None, [], {}, HUGE_INT, 10 ** 30],
    ("A", "range"): ["abc", "1.5", NAN, INF, NEGINF, None, [1.0], {}, True, HUGE_INT, -1.0],
    ("A", "residual"): ["x", NAN, -1.0, INF, None, []],
    ("A", "axis_point"): [["a", "b", "c"], "abc", [1, 2], [[1, 2, 3]], [NAN, 0, 0], [INF, 0, 0], [True, False, True],
                          None, {}, [1, 2, 3, 4], [], [HUGE_INT, 0, 0], [DEEP_LIST, 0, 0]],
    ("A", "axis_direction"): [[0, 0, 0], ["x", "y", "z"], [INF, 0, 0], [1e-320, 0, 0], "up", [NAN, NAN, NAN]],
    ("A", "type"): [5, "helical", None, ["revolute"], ""],
    ("E", "source"): [5, "magic", None, []],
    ("E", "label"): [5, None, [], "", {"a": 1}],
    ("O", "label"): [5, None, [], {"a": 1}],
    ("O", "id"): [5, "", "a" * 200, "bad id\n", None, ["x"], {"a": 1}, "microwave_0"],
    ("E", "id"): [5, "", "bad id\x1b[31m", None, ["x"]],
    ("O", "points"): [5, "missing.member", None, ["o0.points"], {}, "graph.json", "e0.traj_poses"],
    ("E", "feature"): [5, "missing.member", None, "graph.json", "o0.points"],
    ("E", "trajectory"): ["x", 5, {}, {"t": "e0.traj_t"}, {"t": 5, "poses": 5, "quality": 5}, [],
                          {"t": "e0.traj_poses", "poses": "e0.traj_t", "quality": "e0.traj_quality"}],
    ("E", "articulation"): ["x", 5, {}, [], {"type": "revolute"}],
    ("T", "version"): [True, 1.0, "1", 2, None, INF, 0, HUGE_INT],
    ("T", "format"): [5, None, "artisg-scan", ["artisg-graph"]],
    ("T", "quaternion_order"): [["xyzw"], "wxyz", None, 5],
    ("T", "objects"): [{}, "x", [1], [[]], [{"id": 5}], [{}], None, [None]],
    ("T", "elements"): [{}, "x", [5], [None], None],
    ("T", "edges"): [[5], [{"element": 5, "object": []}], [{}], [{"element": ["a"], "object": "b"}],
                     [{"element": {"a": 1}, "object": "cabinet_0"}], "x", None, [None]],
    ("T", "meta"): ["x", [], 5, None, {"feature_encoder": 5}, {"feature_encoder": "nonexistent"},
                    {"feature_encoder": ["hashing"]}, {"feature_encoder": None}, {"deep": DEEP_LIST},
                    {"deep": DEEP_DICT}, {"scene": NAN, "seed": INF}],
}
SCAN_SOURCES = ["kitchen", 5, ["kitchen", 0], {"scene": 5}, {"scene": ["kitchen"]}, {"scene": "kitchen", "seed": "0"},
                {"scene": {"a": 1}}, True, INF, {"scene": "kitchen", "seed": NAN}, {"scene": "kitchen", "seed": [0]}]
MEMORY_COMMANDS = ("show", "show-json", "query", "open")
# graph.json text that is no structure: (label, bytes)
GRAPH_TEXTS = [
    ("empty", b""), ("not json", b"{not json"), ("bom", b"\xef\xbb\xbf{}"),
    ("latin-1", b'{"format": "artisg-gr\xe4ph"}'),
    ("utf-16", '{"format": "artisg-graph"}'.encode("utf-16")), ("top list", b"[]"), ("top number", b"5"),
    ("top null", b"null"), ("deep list", DEEP_LIST.text.encode()), ("deep dict", DEEP_DICT.text.encode()),
    ("huge int", HUGE_INT.text.encode()), ("nan", b"NaN"), ("lone surrogate", b'{"format": "\\ud800"}'),
    ("nul", b"\0" * 64), ("trailing", b"{} {}"),
]


def _graph_members_with(ctx: Context, structure=None, text: bytes | None = None) -> list[Member]:
    members = ctx.graph_members()
    if text is None:
        text = dumps(structure if structure is not None else ctx.graph_structure()).encode("utf-8")
    members["graph.json.npy"] = npy_bytes(np.frombuffer(text, dtype=np.uint8))
    return [Member(n, d) for n, d in members.items()]


def _memory_file(kind: str, rng, ctx: Context, d: Path) -> tuple[Path, str]:
    """Make the broken memory file of `kind` in `d`; returns (path, what was done)."""
    f = d / "memory.npz"
    base = ctx.graph.read_bytes()
    if kind == "flip-graph-json":
        spans = write_zip(f, _graph_members_with(ctx))
        lo, hi = spans["graph.json.npy"]
        n = int(rng.integers(1, 9))
        f.write_bytes(_flip(f.read_bytes(), rng, lo, hi, n))
        return f, f"{n} byte(s) flipped in the compressed graph.json"
    if kind == "flip-member":
        members = _graph_members_with(ctx)
        spans = write_zip(f, members)
        name = _pick(rng, [m.name for m in members if m.name != "graph.json.npy"])
        lo, hi = spans[name]
        f.write_bytes(_flip(f.read_bytes(), rng, lo, hi, int(rng.integers(1, 5))))
        return f, f"bytes flipped in {name}"
    if kind == "flip-anywhere":
        n = int(rng.integers(1, 17))
        f.write_bytes(_flip(base, rng, 0, len(base), n))
        return f, f"{n} byte(s) flipped anywhere"
    if kind == "truncate":
        cut = int(rng.integers(1, len(base)))
        f.write_bytes(base[:cut])
        return f, f"truncated to {cut} of {len(base)} bytes"
    if kind == "tiny":
        v = _pick(rng, [b"", b"P", bytes([int(rng.integers(256))]), b"PK", b"PK\x05\x06" + b"\0" * 18])
        f.write_bytes(v)
        return f, f"{len(v)}-byte file"
    if kind == "directory":
        f.mkdir()
        if rng.random() < 0.5:
            (f / "graph.json.npy").write_bytes(b"x")
        return f, "a folder"
    if kind == "missing":
        (d / "file.txt").write_text("a regular file")
        return str(d / _pick(rng, ["missing.npz", "no/such/dir/m.npz", "file.txt/m.npz"])), "no such file"
    if kind == "not-zip":
        choice = int(rng.integers(7))
        if choice == 0:
            f.write_bytes(rng.bytes(int(rng.integers(1, 4096))))
        elif choice == 1:
            f.write_bytes(gzip.compress(base))
        elif choice == 2:
            f.write_bytes(npy_bytes(np.arange(12.0).reshape(4, 3)))
        elif choice == 3:
            f.write_bytes(npy_bytes(np.array([{"a": 1}], dtype=object), allow_pickle=True))
        elif choice == 4:
            f.write_bytes(json.dumps(ctx.graph_structure()).encode())
        elif choice == 5:
            write_zip(f, [Member("other.npy", npy_bytes(np.zeros(3)))])
        else:
            write_zip(f, [Member("graph.json/", b"", method=0)])
        return f, f"not a memory archive (variant {choice})"
    if kind == "json-field":
        s = ctx.graph_structure()
        (where, key), values = _pick(rng, list(GRAPH_FIELD_MUTATIONS.items()))
        value = _pick(rng, values)
        if where == "T":
            path = (key,)
        elif where == "O":
            path = ("objects", int(rng.integers(len(s["objects"]))), key)
        elif where == "E":
            path = ("elements", int(rng.integers(len(s["elements"]))), key)
        else:
            path = ("elements", int(rng.integers(len(s["elements"]))), "articulation", key)
        _set_path(s, path, value)
        if key == "meta" and isinstance(value, dict):
            value = {**value, "scan_source": {"scene": "pantry", "seed": 3}}  # keep `open` off a full run
            s["meta"] = value
        write_zip(f, _graph_members_with(ctx, s))
        return f, f"graph.json {'.'.join(map(str, path))} = {shown(value)}"
    if kind == "json-text":
        label, text = _pick(rng, GRAPH_TEXTS)
        write_zip(f, _graph_members_with(ctx, text=text))
        return f, f"graph.json text: {label}"
    if kind == "member-array":
        members = ctx.graph_members()
        name = _pick(rng, [n for n in members if n != "graph.json.npy"] + ["graph.json.npy"] * 3)
        good = np.load(io.BytesIO(members[name]))
        n = max(1, good.shape[0] if good.ndim else 1)
        variants = {
            "object": lambda: npy_bytes(np.array([None] * n, dtype=object), allow_pickle=True),
            "string": lambda: npy_bytes(np.array(["abc"] * n)),
            "complex": lambda: npy_bytes(good.astype(np.complex128)),
            "int": lambda: npy_bytes(good.astype(np.int64)),
            "bool": lambda: npy_bytes(good.astype(bool)),
            "float16": lambda: npy_bytes(good.astype(np.float16)),
            "structured": lambda: npy_bytes(np.zeros(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])),
            "scalar": lambda: npy_bytes(np.float64(1.0)),
            "2d": lambda: npy_bytes(np.zeros((n, 4, 2))),
            "nan": lambda: npy_bytes(np.full(good.shape, np.nan) if good.dtype.kind != "u" else good[::-1].copy()),
            "inf": lambda: npy_bytes(np.full(good.shape, np.inf) if good.dtype.kind == "f" else good[::-1].copy()),
            "reversed": lambda: npy_bytes(good[::-1].copy()),
            "empty": lambda: npy_bytes(np.zeros((0,) + good.shape[1:], dtype=good.dtype)),
            "big-endian": lambda: npy_bytes(good.astype(good.dtype.newbyteorder(">"))),
            "huge-values": lambda: npy_bytes(np.full(good.shape, 1e300) if good.dtype.kind == "f" else good),
        }
        label = _pick(rng, list(variants))
        members[name] = variants[label]()
        write_zip(f, [Member(k, v) for k, v in members.items()])
        return f, f"{name} replaced by a {label} array"
    if kind == "forged-header":
        members = ctx.graph_members()
        name = _pick(rng, ["graph.json.npy", "o0.points.npy", "e0.traj_poses.npy", "o1.feature.npy"])
        tib = 1 << 40
        variants = {
            "TiB-1d": npy_header("<f8", (tib,)) + b"\0" * 16,
            "TiB-json": npy_header("|u1", (8 * tib,)) + b"{}",
            "TiB-2d": npy_header("<f4", (tib // 4, 3)) + b"\0" * 24,
            "1e6x1e6": npy_header("<f8", (10 ** 6, 10 ** 6)) + b"\0" * 64,
            "overflow": npy_header("<f8", (2 ** 62, 2 ** 62)) + b"\0" * 8,
            "negative": npy_header("<f8", (-1, 3)) + b"\0" * 8,
            "long-header": npy_header("<f8", (3,), extra="'x': '" + "a" * 60000 + "'"),
            "code-header": npy_header("<f8", (3,), extra="'x': __import__('os').getpid()") + b"\0" * 24,
            "version-9": npy_header("<f8", (3,), version=(9, 9)) + b"\0" * 24,
            "void-GB": npy_header("|V1000000000", (1,)) + b"\0" * 16,
            "object": npy_header("|O", (3,)) + b"\x80\x04N." * 3,
            "short-data": npy_header("<f8", (1000, 3)) + b"\0" * 100,
        }
        label = _pick(rng, list(variants))
        members[name] = variants[label]
        write_zip(f, [Member(k, v) for k, v in members.items()])
        return f, f"{name}: .npy header {label}"
    if kind == "zip-bomb":
        which = _pick(rng, ["graph.json", "spaces", "points"])
        bomb = ctx.bomb(which)
        members = ctx.graph_members()
        members.pop(bomb.name)
        write_zip(f, [Member(k, v) for k, v in members.items()] + [bomb])
        return f, f"zip bomb: {bomb.name} inflates to {bomb.size / 1e9:.1f} GB ({which})"
    if kind == "zip-struct":
        members = _graph_members_with(ctx)
        gj = next(m for m in members if m.name == "graph.json.npy")
        label = _pick(rng, ["aes", "bzip2", "lzma", "encrypted", "bad-crc", "size-lie", "missing-member",
                            "duplicate", "many-members", "stored-size-lie"])
        if label == "aes":
            gj.method = 99
        elif label == "bzip2":
            gj.method = zipfile.ZIP_BZIP2
        elif label == "lzma":
            gj.method = zipfile.ZIP_LZMA
        elif label == "encrypted":
            gj.flags = 0x1
        elif label == "bad-crc":
            gj.method, gj.crc = zipfile.ZIP_STORED, 0x12345678
        elif label == "size-lie":
            gj.size = len(gj.data) * 1000
        elif label == "stored-size-lie":
            gj.method, gj.size = zipfile.ZIP_STORED, 1 << 31
        elif label == "missing-member":
            drop = _pick(rng, [m.name for m in members if m.name != "graph.json.npy"])
            members = [m for m in members if m.name != drop]
            label += f" ({drop})"
        elif label == "duplicate":
            members.append(Member("graph.json.npy", npy_bytes(np.frombuffer(b"{broken", dtype=np.uint8))))
        else:
            members += [Member(f"junk{i}.npy", b"x", method=0) for i in range(30000)]
        write_zip(f, members)
        return f, f"zip structure: {label}"
    if kind == "scan-source":
        s = ctx.graph_structure()
        value = _pick(rng, SCAN_SOURCES)
        s["meta"]["scan_source"] = value
        write_zip(f, _graph_members_with(ctx, s))
        return f, f"meta.scan_source = {shown(value)}"
    raise ValueError(kind)


def _open_refuses(scan_source) -> bool:
    """Whether `artisg open microwave` (kitchen, seed 0) stops at the graph's scan_source instead of running."""
    if not scan_source:
        return False
    if not isinstance(scan_source, dict):
        return True  # refused (or today an AttributeError); if it were ignored, the case would time out
    name, seed = scan_source.get("scene"), scan_source.get("seed")
    return name is not None and (name != "kitchen" or (seed is not None and seed != 0))


MEMORY_KINDS = ("flip-graph-json", "flip-member", "flip-anywhere", "truncate", "tiny", "directory", "missing",
                "not-zip", "json-field", "json-field", "json-field", "json-text", "member-array", "forged-header",
                "zip-bomb", "zip-struct", "scan-source")


def memory_cases(n: int, seed: int) -> list[Case]:
    cases = []
    for i in range(n):
        kind = MEMORY_KINDS[i % len(MEMORY_KINDS)]
        command = MEMORY_COMMANDS[(i // len(MEMORY_KINDS) + i % len(MEMORY_KINDS)) % len(MEMORY_COMMANDS)]
        if kind == "scan-source" and i % 2 == 0:
            command = "open"  # `open` is where scan_source is read

        def prepare(d, i=i, kind=kind, command=command):
            rng = np.random.default_rng([seed, 1, i])
            ctx = CTX
            f, what = _memory_file(kind, rng, ctx, d)
            prep = Prepared([], watch=[d])
            cmd = command
            if cmd == "open" and Path(f).is_file():
                ok, source = loads_as_graph(Path(f))
                if ok and not _open_refuses(source):
                    cmd = "show"  # it loads and is (or may be) this scene's memory: `open` would run the whole task
            if cmd == "show":
                prep.argv = ["graph", "show", str(f)]
            elif cmd == "show-json":
                prep.argv = ["graph", "show", str(f), "--json"]
            elif cmd == "query":
                prep.argv = ["query", str(f), "fridge"]
            else:
                prep.argv = ["open", "microwave", "--graph", str(f)]
            prep.note = what
            return prep

        cases.append(Case(f"memory-{i:04d}", "memory", f"{kind}/{command}", prepare))
    return cases


# ---------------------------------------------------------------------------------------------- track files
TRACK_KINDS = ("big-coords", "nul-line", "long-line", "underscore", "nan-inf", "hex", "few-rows", "non-utf8",
               "directory", "empty", "static", "columns", "quaternions", "separators", "many-rows",
               "special-path", "unicode-digits", "tokens", "real-mutation", "real-mutation", "real-mutation",
               "real-valid")


def _track_file(kind: str, rng, ctx: Context, d: Path) -> tuple[Path, str]:
    f = d / "track.txt"
    rows = synthetic_track(rng, quats=rng.random() < 0.7)
    lines = track_text(rows).splitlines(keepends=True)

    def cells(token_fn, k=None):
        out = []
        k = k or int(rng.integers(1, 4))
        hit = set(rng.choice(len(lines), size=min(k, len(lines)), replace=False).tolist())
        for j, line in enumerate(lines):
            if j in hit:
                parts = line.split()
                parts[int(rng.integers(len(parts)))] = token_fn()
                line = " ".join(parts) + "\n"
            out.append(line)
        return "".join(out)

    if kind == "big-coords":
        v = _pick(rng, ["1e160", "-1e160", "1e308", "-1.7976931348623157e308", "1e-320", "9" * 400])
        if rng.random() < 0.5:
            f.write_text(track_text(rows * 1e160))
            return f, "every coordinate x 1e160"
        f.write_text(cells(lambda: v))
        return f, f"cells = {v[:20]}"
    if kind == "nul-line":
        at = int(rng.integers(len(lines) + 1))
        f.write_bytes("".join(lines[:at]).encode() + b"\0" * NUL_LINE_BYTES + b"\n" + "".join(lines[at:]).encode())
        return f, f"a {NUL_LINE_BYTES // 10**6} MB NUL line at line {at + 1}"
    if kind == "long-line":
        at = int(rng.integers(len(lines) + 1))
        body = _pick(rng, ["1 " * (NUL_LINE_BYTES // 2), "1" * NUL_LINE_BYTES, "# " + "x" * NUL_LINE_BYTES])
        f.write_text("".join(lines[:at]) + body + "\n" + "".join(lines[at:]))
        return f, f"a {NUL_LINE_BYTES // 10**6} MB line ({body[:6]!r}...)"
    if kind == "underscore":
        f.write_text(cells(lambda: _pick(rng, ["1_0", "0_5", "1__0", "_1", "1_"])))
        return f, "cells with underscores (1_0)"
    if kind == "nan-inf":
        f.write_text(cells(lambda: _pick(rng, ["nan", "NaN", "inf", "-inf", "Infinity", "+nan", "-NAN", "1e999"])))
        return f, "nan/inf cells"
    if kind == "hex":
        f.write_text(cells(lambda: _pick(rng, ["0x1p3", "0x10", "0X1.8p1", "0b101", "0o17"])))
        return f, "hex cells"
    if kind == "few-rows":
        k = int(rng.integers(0, 4))
        f.write_text("# a short track\n" + "".join(lines[:k]))
        return f, f"{k} rows"
    if kind == "non-utf8":
        choice = int(rng.integers(5))
        text = "".join(lines).encode()
        if choice == 0:
            data = text[:40] + b"\xe9\xff" + text[40:]
        elif choice == 1:
            data = "".join(lines).encode("utf-16")
        elif choice == 2:
            data = b"# caf\xe9\n" + text
        elif choice == 3:
            data = b"\xc0\xaf" + text
        else:
            data = rng.bytes(2000)
        f.write_bytes(data)
        return f, f"not UTF-8 (variant {choice})"
    if kind == "directory":
        f.mkdir()
        return f, "a folder"
    if kind == "empty":
        v = _pick(rng, ["", "# only a comment\n", "   \n\n\t\n", "\n" * 1000])
        f.write_text(v)
        return f, f"no rows ({v[:12]!r})"
    if kind == "static":
        row = lines[0]
        if rng.random() < 0.5:
            f.write_text(row * 50)
            return f, "50 identical rows"
        r = np.repeat(rows[:1], 50, axis=0) + rng.normal(0, 1e-12, (50, rows.shape[1]))
        f.write_text(track_text(r))
        return f, "a track that moves 1e-12 m"
    if kind == "columns":
        choice = int(rng.integers(4))
        full = synthetic_track(rng)
        if choice == 0:
            text = "".join(" ".join(f"{v:.6f}" for v in (r if j % 2 else r[:3])) + "\n" for j, r in enumerate(full))
        elif choice == 1:
            k = int(rng.integers(4, 7))
            text = track_text(full[:, :k])
        elif choice == 2:
            k = int(rng.integers(1, 3))
            text = track_text(full[:, :k])
        else:
            text = track_text(full[:1]) + track_text(full[1:, :3])
        f.write_text(text)
        return f, f"inconsistent columns (variant {choice})"
    if kind == "quaternions":
        full = synthetic_track(rng)
        choice = int(rng.integers(4))
        j = int(rng.integers(len(full)))
        full[j, 3:7] = [[0, 0, 0, 0], [0, 0, 0, 2], [0, 0, 0, 1e300], [1e-300, 0, 0, 0]][choice]
        f.write_text(track_text(full) if choice != 2 else "".join(
            " ".join(repr(float(v)) for v in r) + "\n" for r in full))
        return f, f"bad quaternion (variant {choice})"
    if kind == "separators":
        sep = _pick(rng, [(",", "\n"), ("\t", "\n"), (" ", "\r\n"), (" ", "\r"), (";", "\n"), ("  ", "\n")])
        f.write_text("".join(sep[0].join(line.split()) + sep[1] for line in lines))
        return f, f"separator {sep[0]!r}, line end {sep[1]!r}"
    if kind == "many-rows":
        n = int(rng.integers(20_000, 60_000))
        f.write_text(track_text(synthetic_track(rng, n=n)))
        return f, f"{n} rows"
    if kind == "special-path":
        f.write_text(track_text(rows))
        return _pick(rng, ["/dev/null", "/dev/zero", "/proc/self/status", str(d / "missing.txt"),
                           str(f) + "/", "/"]), "a special path"
    if kind == "unicode-digits":
        f.write_text(cells(lambda: _pick(rng, ["\u0661.\u0665", "\uff11", "\u00b2", "\u0967\u0966", "1\u00a0"])),
                     encoding="utf-8")
        return f, "non-ASCII digits"
    if kind == "tokens":
        f.write_text(cells(lambda: _pick(rng, ["1e", "--1", "+-1", ".", "-", "1.2.3", "1e5000", "1e-5000", "1,5",
                                              "1/2", "true", "None", "0e0", "+.5"])))
        return f, "odd number tokens"
    if kind in ("real-mutation", "real-valid"):
        tracks = ctx.real_tracks()
        if not tracks:
            f.write_text("".join(lines))
            return f, "(no real tracks here: the synthetic track)"
        src = _pick(rng, tracks)
        text = src.read_text(errors="replace")
        if kind == "real-valid":
            f.write_text(text)
            return f, f"{src.name} unchanged"
        rl = text.splitlines(keepends=True)
        op = _pick(rng, ["flip", "delete", "duplicate", "drop-column", "insert-token", "cut", "reverse", "shuffle",
                         "scale", "freeze", "garbage"])
        if op == "flip":
            data = _flip(text.encode(), rng, 0, len(text), int(rng.integers(1, 20)))
            f.write_bytes(data)
        else:
            if op == "delete":
                keep = rng.random(len(rl)) > rng.uniform(0.3, 0.99)
                rl = [x for x, k in zip(rl, keep) if k]
            elif op == "duplicate":
                rl = [x for x in rl for _ in range(int(rng.integers(1, 4)))]
            elif op == "drop-column":
                c = int(rng.integers(7))
                rl = [" ".join(p for k, p in enumerate(x.split()) if k != c) + "\n" for x in rl]
            elif op == "insert-token":
                j = int(rng.integers(len(rl)))
                rl.insert(j, _pick(rng, ["nan nan nan\n", "x y z\n", "1 2\n", "\0\n", "1e400 0 0\n"]))
            elif op == "cut":
                rl = ["".join(rl)[: int(rng.integers(len(text)))]]
            elif op == "reverse":
                rl = rl[::-1]
            elif op == "shuffle":
                rl = [rl[k] for k in rng.permutation(len(rl))]
            elif op == "scale":
                s = _pick(rng, [1e3, 1e-6, -1.0, 1e200])
                rl = [" ".join(repr(float(p) * s) if k < 3 else p for k, p in enumerate(x.split())) + "\n"
                      for x in rl if x.strip() and not x.startswith("#")]
            elif op == "freeze":
                rl = rl[:1] * len(rl)
            else:
                rl.append(rng.bytes(64).decode("latin1"))
            f.write_text("".join(rl), encoding="utf-8", errors="surrogateescape")
        return f, f"{src.parent.name}/{src.name}: {op}"
    raise ValueError(kind)


def track_cases(n: int, seed: int) -> list[Case]:
    cases = []
    for i in range(n):
        kind = TRACK_KINDS[i % len(TRACK_KINDS)]

        def prepare(d, i=i, kind=kind):
            rng = np.random.default_rng([seed, 2, i])
            f, what = _track_file(kind, rng, CTX, d)
            argv = ["estimate", str(f)] + (["--json"] if i % 3 == 0 else [])
            prep = Prepared(argv, watch=[d])
            prep.note = what
            return prep

        cases.append(Case(f"track-{i:04d}", "track", kind, prepare))
    return cases


# ---------------------------------------------------------------------------------------------- scan folders
SCAN_MANIFEST_MUTATIONS = {
    ("format",): [5, None, "artisg-graph", ["artisg-scan"]],
    ("version",): ["1", True, 1.0, 2, None, INF, HUGE_INT],
    ("depth_unit_m",): ["0.001", 0.01, None, NAN, 0.0010000001],
    ("intrinsics",): [None, [], "x", {}, {"width": "abc", "height": 120, "fx": 120, "fy": 120, "cx": 79.5, "cy": 59.5}],
    ("intrinsics", "width"): [-1, 0, INF, NAN, "160", 1e10, 160.5, HUGE_INT, True],
    ("intrinsics", "fx"): [NAN, 0, -1, INF, "x", None],
    ("intrinsics", "cx"): [1e300, NAN, -1e9],
    ("frames",): [[], {}, "x", [5], [None], None, [[]]],
    ("frames", 0, "color"): [5, None, ["a"], {}, "", ".", "color", "color/", "/etc/hostname", "/dev/zero",
                             "/proc/self/environ", "../../../../etc/passwd", "color/missing.png", "scan.json"],
    ("frames", 1, "depth"): [5, None, "depth", "/dev/null", "color/000001.png", "instances/000001.png"],
    ("frames", 0, "instances"): [5, ["a"], "instances", "color/000000.png", "depth/000000.png"],
    ("frames", 1, "t"): ["x", NAN, INF, 1e400, True, -5.0, 0.0, None, [0.1]],
    ("frames", 2, "T_world_cam"): [[1.0] * 15, ["a"] * 16, [NAN] * 16, "identity", None, [[1, 0, 0, 0]] * 4,
                                   [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1], [INF] + [0] * 15,
                                   [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2], [DEEP_LIST] * 16],
    ("instances",): [["cabinet"], "x", 5, {"1": "cabinet"}, {"one": {"label": "x"}}, {"1e400": {"label": "x"}},
                     {"1": {"label": None}}, {"-1": {"label": "x"}}, {"9" * 30: {"label": "x"}}, {"1": {}},
                     {"1": {"label": ["a", "b"]}}, {"1": {"label": DEEP_LIST}}],
    ("source",): ["x", 5, DEEP_LIST, DEEP_DICT, None],
    ("anchor",): ["x", {}, {"dictionary": 5}, {"id": -1}, [], 5, {"dictionary": "DICT_4X4_50", "id": NAN,
                                                                   "side_m": -1}],
}
SCAN_KINDS = ("manifest", "manifest", "manifest", "manifest", "frame-folder", "deep-nesting", "corrupt-png",
              "zero-depth", "depth-odd", "scan-json", "symlink-loop", "argument", "instance-images", "valid")


def _png(image: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", image)
    assert ok
    return buf.tobytes()


def _scan_folder(kind: str, rng, ctx: Context, d: Path) -> tuple[Path, str, list]:
    """A broken copy of the base scan in `d`; returns (scan path, what, extra build options)."""
    scan = d / "scan"
    shutil.copytree(ctx.scan, scan)
    manifest_path = scan / "scan.json"
    meta = json.loads(manifest_path.read_text())
    extra: list = []

    def save(m):
        manifest_path.write_text(dumps(m))

    if kind == "manifest":
        path, values = _pick(rng, list(SCAN_MANIFEST_MUTATIONS.items()))
        value = _pick(rng, values)
        _set_path(meta, path, value)
        save(meta)
        return scan, f"scan.json {'.'.join(map(str, path))} = {shown(value)}", extra
    if kind == "frame-folder":
        j = int(rng.integers(3))
        sub = _pick(rng, ["color", "depth", "instances"])
        p = scan / sub / f"{j:06d}.png"
        p.unlink()
        p.mkdir()
        return scan, f"{sub}/{j:06d}.png is a folder", extra
    if kind == "deep-nesting":
        where = _pick(rng, ["source", "frames0", "top", "instances"])
        if where == "top":
            manifest_path.write_text(DEEP_LIST.text)
        elif where == "frames0":
            meta["frames"][0]["extra"] = DEEP_DICT
            save(meta)
        else:
            meta[where] = _pick(rng, [DEEP_LIST, DEEP_DICT])
            save(meta)
        return scan, f"{DEEP}-deep JSON in {where}", extra
    if kind == "corrupt-png":
        j = int(rng.integers(3))
        sub = _pick(rng, ["color", "depth", "instances"])
        p = scan / sub / f"{j:06d}.png"
        data = p.read_bytes()
        op = _pick(rng, ["flip-idat", "cut-after-ihdr", "cut-half", "zero-bytes", "garbage-after-header",
                         "8-bit-depth", "16-bit-colour", "wrong-size", "gray-colour", "jpeg"])
        if op == "flip-idat":
            data = _flip(data, rng, 40, len(data) - 12, int(rng.integers(4, 40)))
        elif op == "cut-after-ihdr":
            data = data[:33]
        elif op == "cut-half":
            data = data[: len(data) // 2]
        elif op == "zero-bytes":
            data = b""
        elif op == "garbage-after-header":
            data = data[:33] + rng.bytes(500)
        elif op == "8-bit-depth":
            data = _png(np.full((SCAN_H, SCAN_W), 200, np.uint8))
        elif op == "16-bit-colour":
            data = _png(np.full((SCAN_H, SCAN_W, 3), 1000, np.uint16))
        elif op == "wrong-size":
            data = _png(np.zeros((SCAN_H // 2, SCAN_W, 3) if sub == "color" else (SCAN_H // 2, SCAN_W), np.uint8
                                 if sub == "color" else np.uint16))
        elif op == "gray-colour":
            data = _png(np.full((SCAN_H, SCAN_W), 100, np.uint8))
        else:
            import cv2

            data = cv2.imencode(".jpg", np.zeros((SCAN_H, SCAN_W, 3), np.uint8))[1].tobytes()
        p.write_bytes(data)
        return scan, f"{sub}/{j:06d}.png: {op}", extra
    if kind == "zero-depth":
        frames = range(3) if rng.random() < 0.6 else [int(rng.integers(3))]
        for j in frames:
            (scan / "depth" / f"{j:06d}.png").write_bytes(_png(np.zeros((SCAN_H, SCAN_W), np.uint16)))
        if rng.random() < 0.3:
            extra = ["--segmenter", "geometric"]
        return scan, f"all-zero depth in frame(s) {list(frames)}", extra
    if kind == "depth-odd":
        op = _pick(rng, ["max", "metres", "one-pixel", "noise", "near"])
        for j in range(3):
            if op == "max":
                img = np.full((SCAN_H, SCAN_W), 65535, np.uint16)
            elif op == "metres":
                img = rng.integers(1, 4, (SCAN_H, SCAN_W)).astype(np.uint16)
            elif op == "one-pixel":
                img = np.zeros((SCAN_H, SCAN_W), np.uint16)
                img[60, 80] = 1500
            elif op == "noise":
                img = rng.integers(0, 65535, (SCAN_H, SCAN_W)).astype(np.uint16)
            else:
                img = np.full((SCAN_H, SCAN_W), 60, np.uint16)
            (scan / "depth" / f"{j:06d}.png").write_bytes(_png(img))
        if rng.random() < 0.4:
            extra = ["--segmenter", "geometric"]
        return scan, f"depth images: {op}", extra
    if kind == "scan-json":
        op = _pick(rng, ["missing", "directory", "empty", "latin-1", "top-list", "bom", "trailing", "null"])
        manifest_path.unlink()
        if op == "directory":
            manifest_path.mkdir()
        elif op == "empty":
            manifest_path.write_text("")
        elif op == "latin-1":
            manifest_path.write_bytes(json.dumps(meta).encode()[:-1] + b', "x": "\xe9"}')
        elif op == "top-list":
            manifest_path.write_text("[]")
        elif op == "bom":
            manifest_path.write_bytes(b"\xef\xbb\xbf" + json.dumps(meta).encode())
        elif op == "trailing":
            manifest_path.write_text(json.dumps(meta) + "\n{}")
        elif op == "null":
            manifest_path.write_text("null")
        return scan, f"scan.json: {op}", extra
    if kind == "symlink-loop":
        sub = _pick(rng, ["color", "depth", "scan.json"])
        p = scan / "scan.json" if sub == "scan.json" else scan / sub / "000000.png"
        p.unlink()
        os.symlink(p.name, p)
        return scan, f"{p.relative_to(scan)} is a symlink to itself", extra
    if kind == "argument":
        op = _pick(rng, ["file", "missing", "empty-dir", "dev", "trailing-slash-file"])
        if op == "file":
            f = d / "scan.txt"
            f.write_text("not a folder")
            return f, "SCAN_DIR is a regular file", extra
        if op == "missing":
            return d / "no-such-scan", "SCAN_DIR does not exist", extra
        if op == "empty-dir":
            e = d / "empty"
            e.mkdir()
            return e, "SCAN_DIR is an empty folder", extra
        if op == "dev":
            return Path("/dev"), "SCAN_DIR is /dev", extra
        return str(scan / "scan.json") + "/", "SCAN_DIR is scan.json/", extra
    if kind == "instance-images":
        op = _pick(rng, ["unlabelled-id", "all-zero", "one-missing", "8-bit", "huge-id", "labels-flag"])
        if op == "unlabelled-id":
            img = np.zeros((SCAN_H, SCAN_W), np.uint16)
            img[30:90, 40:120] = 7
            for j in range(3):
                (scan / "instances" / f"{j:06d}.png").write_bytes(_png(img))
        elif op == "all-zero":
            for j in range(3):
                (scan / "instances" / f"{j:06d}.png").write_bytes(_png(np.zeros((SCAN_H, SCAN_W), np.uint16)))
        elif op == "one-missing":
            meta["frames"][1].pop("instances")
            save(meta)
            extra = ["--segmenter", "labels"]
        elif op == "8-bit":
            (scan / "instances" / "000000.png").write_bytes(_png(np.ones((SCAN_H, SCAN_W), np.uint8)))
        elif op == "huge-id":
            img = np.full((SCAN_H, SCAN_W), 65535, np.uint16)
            (scan / "instances" / "000002.png").write_bytes(_png(img))
            meta["instances"]["65535"] = {"label": "x" * 10000}
            save(meta)
        else:
            for fr in meta["frames"]:
                fr.pop("instances")
            meta.pop("instances")
            save(meta)
            extra = ["--segmenter", "labels"]
        return scan, f"instance images: {op}", extra
    if kind == "valid":
        extra = _pick(rng, [[], ["--segmenter", "geometric"], ["--k", "1"], ["--selection", "random"]])
        return scan, "the valid base scan", extra
    raise ValueError(kind)


def scan_cases(n: int, seed: int) -> list[Case]:
    cases = []
    for i in range(n):
        kind = SCAN_KINDS[i % len(SCAN_KINDS)]

        def prepare(d, i=i, kind=kind):
            rng = np.random.default_rng([seed, 3, i])
            scan, what, extra = _scan_folder(kind, rng, CTX, d)
            out = d / "out" / "graph.npz"
            out.parent.mkdir()
            prep = Prepared(["build", str(scan), "--out", str(out), "--encoder", "hashing", *extra],
                            watch=[d, out.parent])
            if i % 2 == 0:  # a previous output at --out: intact after a failed build
                shutil.copy(CTX.graph, out)
                prep.protect.append(out)
            prep.note = what
            return prep

        cases.append(Case(f"scan-{i:04d}", "scan", kind, prepare))
    return cases


# --------------------------------------------------------------------------------------------- user scenes
SIDECAR_MUTATIONS = {
    ("version",): [2, "1", True, None, 1.5, INF, HUGE_INT],
    ("objects",): [[], {}, "x", [5], [None], None, [[]], DEEP_LIST],
    ("objects", 0, "body"): [None, 5, "nonexistent", ["cabinet"], "", "world"],
    ("objects", 0, "label"): [5, None, "", ["cabinet"], {"a": 1}],
    ("objects", 0, "id"): [5, "", "bad id\n", "a" * 500, None, "bad\x1b[31mid", "../etc"],
    ("objects", 0, "colour"): ["red"],
    ("objects", 0, "joints"): ["x", [5], [{"name": 5}], [{"name": "nonexistent"}], [{}], {},
                               [{"name": "door_hinge", "closed": "a"}], [{"name": "door_hinge", "closed": NAN}],
                               [{"name": "door_hinge", "open": INF}], [{"name": "door_hinge", "open": -1.0}],
                               [{"name": "door_hinge", "open": 100.0}], [{"name": "door_hinge", "open": HUGE_INT}],
                               [{"name": "door_hinge", "extra": 1}], [{"name": "door_hinge"}, {"name": "door_hinge"}]],
    ("objects", 0, "elements"): ["x", [5], [{}], [{"label": "lever", "geoms": ["drawer_knob"]}],
                                 [{"label": 5, "geoms": ["drawer_knob"]}], [{"label": "knob", "geoms": []}],
                                 [{"label": "knob", "geoms": "drawer_knob"}], [{"label": "knob", "geoms": [5]}],
                                 [{"label": "knob", "geoms": ["handel"]}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "joint": 5}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "joint": "nonexistent"}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "visible": "yes"}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "detail": 5}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "id": "cabinet_0"}],
                                 [{"label": "knob", "geoms": ["drawer_knob"], "colour": 1}],
                                 [{"label": "knob", "geoms": ["drawer_knob"] * 10000}]],
    ("anchor_pose_world",): ["x", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [[NAN] * 4] * 4, [[2, 0, 0, 0], [0, 2, 0, 0],
                             [0, 0, 2, 0], [0, 0, 0, 1]], [[INF] * 4] * 4, [["a"] * 4] * 4, 5, [[1, 0, 0, 0]] * 4],
    ("unknown_key",): [1],
}
SIDECAR_KINDS = ("field", "field", "field", "field", "file")


def sidecar_cases(n: int, seed: int) -> list[Case]:
    cases = []
    for i in range(n):
        kind = SIDECAR_KINDS[i % len(SIDECAR_KINDS)]

        def prepare(d, i=i, kind=kind):
            rng = np.random.default_rng([seed, 4, i])
            xml = d / "room.xml"
            shutil.copy(EXAMPLE_SCENE, xml)
            side = d / "room.artisg.json"
            doc = json.loads(EXAMPLE_SCENE.with_name("example_cabinet.artisg.json").read_text())
            if kind == "field":
                path, values = _pick(rng, list(SIDECAR_MUTATIONS.items()))
                value = _pick(rng, values)
                _set_path(doc, path, value)
                side.write_text(dumps(doc))
                what = f"sidecar {'.'.join(map(str, path))} = {shown(value)}"
            else:
                op = _pick(rng, ["missing", "directory", "empty", "not-json", "latin-1", "top-list", "deep", "huge-int",
                                 "duplicate-keys", "bad-xml", "xml-directory", "xml-missing", "nan"])
                if op == "missing":
                    pass
                elif op == "directory":
                    side.mkdir()
                elif op == "empty":
                    side.write_text("")
                elif op == "not-json":
                    side.write_text("{objects: [")
                elif op == "latin-1":
                    side.write_bytes(b'{"version": 1, "objects": [{"body": "cabinet", "label": "caf\xe9"}]}')
                elif op == "top-list":
                    side.write_text("[]")
                elif op == "deep":
                    side.write_text(DEEP_LIST.text)
                elif op == "huge-int":
                    side.write_text('{"version": ' + HUGE_INT.text + ', "objects": []}')
                elif op == "duplicate-keys":
                    side.write_text('{"version": 1, "version": 2, "objects": []}')
                elif op == "nan":
                    side.write_text('{"version": NaN, "objects": NaN}')
                else:
                    side.write_text(json.dumps(doc))
                    if op == "bad-xml":
                        xml.write_text("<mujoco><worldbody><body name='cabinet'>")
                    elif op == "xml-directory":
                        xml.unlink()
                        xml.mkdir()
                    else:
                        xml.unlink()
                what = f"sidecar file: {op}"
            out = d / "room.png"
            prep = Prepared(["scene", "render", str(xml), "--width", "16", "--height", "16", "--out", str(out)],
                            watch=[d])
            if i % 2 == 0:
                out.write_bytes(b"previous picture")
                prep.protect.append(out)
            prep.note = what
            return prep

        cases.append(Case(f"sidecar-{i:04d}", "sidecar", kind, prepare))
    return cases


# ---------------------------------------------------------------------------------------------------- saving
SAVE_TARGETS = ("proc", "sys", "under-file", "full-node", "missing-parent", "folder", "empty", "long-name",
                "previous-broken-input")
STDOUT_COMMANDS = (["scene", "list"], ["scene", "list", "--json"], ["graph", "show", "@GRAPH", "--json"],
                   ["graph", "show", "@GRAPH"], ["estimate", "@TRACK"], ["query", "@GRAPH", "the microwave"],
                   ["--help"],
                   ["build", "--help"], ["--version"])
SAVING_KINDS = ("out-build", "out-render", "stdout-devfull", "stdout-closed", "stdout-head1", "out-build",
                "out-render", "stdout-devfull", "stdout-closed", "stdout-head1", "out-scan", "out-refine", "signal")


def _out_target(target: str, d: Path, name: str) -> tuple[str, Prepared]:
    """An --out path for `target`, with the checks that go with it."""
    prep = Prepared([], watch=[d], expect_nonzero=True)
    if target == "proc":
        return f"/proc/artisg-fuzz-{name}", prep
    if target == "sys":
        return f"/sys/artisg-fuzz-{name}", prep
    if target == "under-file":
        (d / "file.txt").write_text("a regular file")
        prep.protect.append(d / "file.txt")
        return str(d / "file.txt" / name), prep
    if target == "full-node":
        p = d / name
        if not CTX.can_mknod():
            prep.skip = "cannot make a private /dev/full node here (mknod refused)"
            return str(p), prep
        full_node(p)
        prep.devnodes.append(p)
        return str(p), prep
    if target == "missing-parent":
        return str(d / "no" / "such" / name), prep
    if target == "folder":
        (d / name).mkdir()
        (d / name / "keep.txt").write_text("keep")
        prep.protect.append(d / name / "keep.txt")
        return str(d / name), prep
    if target == "empty":
        return "", prep
    if target == "long-name":
        return str(d / ("x" * 300 + name)), prep
    raise ValueError(target)


def saving_cases(n: int, seed: int) -> list[Case]:
    cases = []
    for i in range(n):
        kind = SAVING_KINDS[i % len(SAVING_KINDS)]
        round_ = i // len(SAVING_KINDS)

        def prepare(d, i=i, kind=kind, round_=round_):
            rng = np.random.default_rng([seed, 5, i])
            if kind in ("out-build", "out-render", "out-scan"):
                target = SAVE_TARGETS[(round_ * 3 + i) % len(SAVE_TARGETS)]
                if kind == "out-scan" and target in ("empty", "previous-broken-input"):
                    target = "folder"
                name = {"out-build": "graph.npz", "out-render": "picture.png", "out-scan": "scan"}[kind]
                if target == "previous-broken-input":
                    out = d / name
                    out.write_bytes(b"previous output")
                    prep = Prepared([], watch=[d], protect=[out], expect_nonzero=True)
                    bad = d / "bad.xml"
                    bad.write_text("<mujoco>")
                    source = str(bad) if kind == "out-render" else str(d / "missing-scan")
                    out = str(out)
                else:
                    out, prep = _out_target(target, d, name)
                    source = "tabletop" if kind != "out-build" else str(CTX.scan)
                if kind == "out-build":
                    prep.argv = ["build", source, "--out", out, "--encoder", "hashing"]
                elif kind == "out-render":
                    prep.argv = ["scene", "render", source, "--width", "16", "--height", "16", "--out", out]
                else:
                    prep.argv = ["scan", "tabletop", "--frames", "1", "--noise", "none", "--out", out]
                    if target == "folder" and rng.random() < 0.5:
                        prep.argv += ["--truth", "/proc/artisg-fuzz-truth.json"]
                prep.note = f"--out {target}"
                return prep
            if kind == "out-refine":
                out = d / "refined.npz"
                shutil.copy(CTX.graph, out)
                demo = d / "demo"
                demo.mkdir()
                (demo / "demo.json").write_text(_pick(rng, ["{", "[]", '{"format": "artisg-demo", "version": 1}']))
                prep = Prepared(["refine", str(CTX.graph), str(demo), "--out", str(out)], watch=[d], protect=[out],
                                expect_nonzero=True)
                prep.note = "refine with a broken demo folder over a previous output"
                return prep
            if kind == "signal":
                out = d / "graph.npz"
                shutil.copy(CTX.graph, out)
                sig = _pick(rng, [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
                delay = float(rng.uniform(0.2, 1.5))
                prep = Prepared(["build", str(CTX.scan), "--out", str(out), "--encoder", "hashing"], watch=[d],
                                protect=[out], send_signal=(sig, delay), protect_allows_new_memory=True)
                prep.note = f"{signal.Signals(sig).name} after {delay:.1f} s"
                return prep
            argv = list(STDOUT_COMMANDS[(round_ + i) % len(STDOUT_COMMANDS)])
            argv = [str(CTX.graph) if a == "@GRAPH" else a for a in argv]
            if "@TRACK" in argv:
                track = d / "track.txt"
                track.write_text(track_text(synthetic_track(rng, n=400)))
                argv = [str(track) if a == "@TRACK" else a for a in argv]
            mode = kind.split("-")[1]
            prep = Prepared(argv, watch=[d], stdout=mode, expect_nonzero=(mode == "devfull"))
            prep.note = f"stdout {mode}"
            return prep

        cases.append(Case(f"saving-{i:04d}", "saving", kind, prepare))
    return cases


# ---------------------------------------------------------------------------------------------- arguments
def _numeric_table():
    """(label, argv before the option, option, bad values, strict) for every numeric option of every command.
    strict: the value must be refused with exit 2; else any allowed exit, within the time limit."""
    neg = ["-1"]
    huge = ["1" + "0" * 30]
    floats = ["nan", "inf", "-1"]
    g, s = "@GRAPH", "@SCAN"
    return [
        ("build", ["build", s, "--out", "@OUT/g.npz", "--encoder", "hashing"], "--k", ["0"] + neg + huge, True),
        ("build", ["build", s, "--out", "@OUT/g.npz", "--encoder", "hashing"], "--seed", neg, True),
        ("build", ["build", s, "--out", "@OUT/g.npz", "--encoder", "hashing"], "--seed", huge, False),
        ("render", ["scene", "render", "tabletop", "--width", "16", "--height", "16", "--out", "@OUT/p.png"], "--seed",
         neg, True),
        ("render", ["scene", "render", "tabletop", "--width", "16", "--height", "16", "--out", "@OUT/p.png"], "--seed",
         huge, False),
        ("render", ["scene", "render", "tabletop", "--height", "16", "--out", "@OUT/p.png"], "--width",
         ["0", "15", "4097"] + neg + huge, True),
        ("render", ["scene", "render", "tabletop", "--width", "16", "--out", "@OUT/p.png"], "--height",
         ["0", "4097"] + neg + huge, True),
        ("scan", ["scan", "tabletop", "--frames", "1", "--noise", "none", "--out", "@OUT/scan"], "--seed", neg, True),
        ("scan", ["scan", "tabletop", "--noise", "none", "--out", "@OUT/scan"], "--frames", ["0"] + neg + huge, True),
        ("query", ["query", g, "fridge"], "--top", ["0"] + neg, True),
        ("query", ["query", g, "fridge"], "--top", huge, False),
        ("demo", ["demo", "kitchen", "--object", "microwave", "--out", "@OUT/demo"], "--seed", neg, True),
        ("demo", ["demo", "kitchen", "--object", "microwave", "--out", "@OUT/demo"], "--demo-seed", neg, True),
        ("demo", ["demo", "kitchen", "--object", "microwave", "--out", "@OUT/demo"], "--duration",
         floats + ["0", "1e30"], True),
        ("memory", ["memory", "kitchen", "--out", "@OUT/m.npz", "--encoder", "hashing"], "--seed", neg, True),
        ("memory", ["memory", "kitchen", "--out", "@OUT/m.npz", "--encoder", "hashing"], "--frames",
         ["0"] + neg + huge, True),
        ("memory", ["memory", "kitchen", "--out", "@OUT/m.npz", "--encoder", "hashing"], "--demo-fps",
         floats + ["0", "1e30"], True),
        ("open", ["open", "microwave", "--graph", g], "--seed", neg, True),
        ("open", ["open", "microwave", "--graph", g], "--seed", huge, False),
        ("rollouts", ["rollouts", "--n", "1"], "--seed", neg, True),
        ("rollouts", ["rollouts"], "--n", ["0"] + neg + huge, True),
        ("rollouts", ["rollouts", "--n", "1"], "--workers", ["0"] + neg + huge, True),
        ("eval-graph", ["eval", "graph", "--scenes", "tabletop", "--frames", "2", "--encoder", "hashing"], "--seeds",
         neg, True),
        ("eval-graph", ["eval", "graph", "--scenes", "tabletop", "--seeds", "0", "--encoder", "hashing"], "--frames",
         ["0", "1"] + neg + huge, True),
        ("eval-graph", ["eval", "graph", "--scenes", "tabletop", "--seeds", "0", "--frames", "2", "--encoder",
                        "hashing"], "--k", ["0"] + neg + huge, True),
        ("eval-graph", ["eval", "graph", "--scenes", "tabletop", "--seeds", "0", "--frames", "2", "--encoder",
                        "hashing"], "--demo-fps", floats + ["0", "1e30"], True),
        ("eval-graph", ["eval", "graph", "--scenes", "tabletop", "--seeds", "0", "--frames", "2", "--encoder",
                        "hashing", "--variants", "human"], "--demo-open-s", floats + ["0", "1e30"], True),
        ("eval-tracking", ["eval", "tracking", "--fault-n", "0"], "--n", ["0"] + neg + huge, True),
        ("eval-tracking", ["eval", "tracking", "--n", "1"], "--fault-n", neg + huge, True),
        ("eval-tracking", ["eval", "tracking", "--n", "1", "--fault-n", "0"], "--workers", ["0"] + neg + huge, True),
        ("refine", ["refine", g, "@OUT/demo", "--out", "@OUT/r.npz"], "--attach-distance", floats + ["0", "1e30"],
         True),
    ]


CONTROL_NAMES = ["a\nb", "\x1b[31mred\x1b[0m", "bell\x07", "cr\rx", "tab\tx", "del\x7f", "csi\u009b31m",
                 "rtl\u202egnp", "nel\u0085x", "line\u2028sep", "nul\\0", "\x1b]0;title\x07"]


def args_cases(n: int, seed: int) -> list[Case]:
    specs = []  # (kind, builder(d) -> Prepared)
    for label, base, option, values, strict in _numeric_table():
        for value in values:
            specs.append((f"{label} {option} {value[:12]}", base, option, value, strict))
    cases: list[Case] = []

    def numeric(d, base, option, value, strict):
        argv = []
        for a in base:
            if a == "@GRAPH":
                a = str(CTX.graph)
            elif a == "@SCAN":
                a = str(CTX.scan)
            elif a.startswith("@OUT"):
                a = str(d) + a[4:]
            argv.append(a)
        # `--opt=value` keeps argparse from reading "-1" as an option
        prep = Prepared(argv + [f"{option}={value}"], watch=[d], timeout=ARG_TIMEOUT_S,
                        expect_exit=frozenset({2}) if strict else None)
        prep.note = f"{option} {value}"
        return prep

    def special(kind: str):
        def prepare(d):
            prep = Prepared([], watch=[d], timeout=ARG_TIMEOUT_S)
            if kind.startswith("open-unknown"):
                target = {"open-unknown": "toaster", "open-unknown-2": "the toaster",
                          "open-unknown-3": "open the toaster"}[kind]
                prep.argv = ["open", target]
                prep.expect_exit, prep.max_seconds = frozenset({2}), FAST_FAIL_S
                prep.timeout = 3 * FAST_FAIL_S
            elif kind == "eval-graph-k0":
                prep.argv = ["eval", "graph", "--k", "0"]
                prep.expect_exit = frozenset({2})
            elif kind == "open-bad-scene":
                prep.argv = ["open", "microwave", "--scene", "nowhere"]
                prep.expect_exit = frozenset({2})
            elif kind == "open-empty-target":
                prep.argv = ["open", "   "]
                prep.expect_exit = frozenset({2})
            elif kind == "unknown-verb":
                prep.argv = ["frobnicate"]
                prep.expect_exit = frozenset({2})
            elif kind == "no-args":
                prep.argv = []
                prep.expect_exit = frozenset({2})
            elif kind == "missing-subverb":
                prep.argv = ["graph"]
                prep.expect_exit = frozenset({2})
            elif kind == "long-path":
                prep.argv = ["graph", "show", "/tmp/" + "x" * 100_000]
                prep.expect_exit = frozenset({2})
            elif kind == "long-name":
                prep.argv = ["estimate", str(d / ("x" * 5000))]
                prep.expect_exit = frozenset({2})
            elif kind == "long-target":
                prep.argv = ["open", "microwave " * 10_000, "--graph", str(CTX.graph)]
                prep.expect_exit = frozenset({2})
            elif kind == "bad-encoder":
                prep.argv = ["build", str(CTX.scan), "--out", str(d / "g.npz"), "--encoder", "nonexistent"]
                prep.expect_exit = frozenset({2})
            elif kind == "bad-method":
                prep.argv = ["open", "microwave", "--method", "magic"]
                prep.expect_exit = frozenset({2})
            elif kind == "record-conflict":
                prep.argv = ["build", str(CTX.scan), "--out", str(d / "g.npz"), "--encoder", "hashing",
                             "--rerun-spawn"]
                prep.expect_exit = frozenset({2})
            elif kind == "bytes-path":
                prep.argv = ["graph", "show", os.fsencode(str(d)) + b"/\xff\xfe.npz"]
                prep.expect_exit = frozenset({2})
            return prep

        return prepare

    def control(name: str, verb: str, exists: bool):
        def prepare(d):
            p = d / (name + {"show": ".npz", "query": ".npz", "estimate": ".txt", "build": "", "render": ".xml",
                             "open": ".npz"}[verb])
            if exists:
                if verb == "build":
                    p.mkdir()
                    (p / "scan.json").write_text("{broken")
                else:
                    p.write_bytes(b"broken \x1b[2J content\n")
            argv = {"show": ["graph", "show", str(p)], "query": ["query", str(p), "fridge"],
                    "estimate": ["estimate", str(p)],
                    "build": ["build", str(p), "--out", str(d / "g.npz"), "--encoder", "hashing"],
                    "render": ["scene", "render", str(p), "--width", "16", "--height", "16", "--out",
                               str(d / "p.png")],
                    "open": ["open", "microwave", "--graph", str(p)]}[verb]
            prep = Prepared(argv, watch=[d], timeout=ARG_TIMEOUT_S, expect_exit=frozenset({2}))
            prep.note = f"path {name!r} ({'broken file' if exists else 'missing'})"
            return prep

        return prepare

    specials = ["open-unknown", "open-unknown-2", "eval-graph-k0", "open-bad-scene", "open-empty-target",
                "unknown-verb", "no-args", "missing-subverb", "long-path", "long-name", "long-target", "bad-encoder",
                "bad-method", "record-conflict", "bytes-path"]
    verbs = ["show", "estimate", "query", "build", "render", "open"]
    builders = [(f"special {k}", special(k)) for k in specials]
    builders += [(f"control {verbs[j % len(verbs)]}", control(name, verbs[j % len(verbs)], j % 2 == 0))
                 for j, name in enumerate(CONTROL_NAMES)]
    numerics = [(f"numeric {k}", (lambda d, b=b, o=o, v=v, s=s: numeric(d, b, o, v, s))) for k, b, o, v, s in specs]
    room = n - len(builders)
    if 0 < room < len(numerics):  # an even spread over the commands and options
        numerics = [numerics[int(j)] for j in np.linspace(0, len(numerics) - 1, room).round()]
    builders += numerics
    rng = np.random.default_rng([seed, 6])
    while len(builders) < n:  # more control-character paths, seeded
        name = "".join(_pick(rng, ["a", "\n", "\x1b[1m", "\r", "\x07", "\t", "\u009b", "\x7f", "\u202e", "b", " "])
                       for _ in range(6))
        j = len(builders)
        builders.append((f"control {verbs[j % len(verbs)]}", control(name, verbs[j % len(verbs)], j % 2 == 0)))
    for i, (kind, builder) in enumerate(builders[:n]):
        cases.append(Case(f"args-{i:04d}", "args", kind, builder))
    return cases


GENERATORS = {"memory": memory_cases, "track": track_cases, "scan": scan_cases, "sidecar": sidecar_cases,
              "saving": saving_cases, "args": args_cases}


def allocate(total: int, categories: list[str]) -> dict[str, int]:
    weights = np.array([CATEGORIES[c] for c in categories])
    share = np.floor(weights / weights.sum() * total).astype(int)
    share[: total - share.sum()] += 1
    return dict(zip(categories, (int(s) for s in share)))


def corpus(seed: int, total: int, categories: list[str]) -> list[Case]:
    """The whole seeded corpus (cases are made lazily: prepare() writes their inputs)."""
    cases = []
    for cat, n in allocate(total, categories).items():
        cases += GENERATORS[cat](n, seed)
    return cases


SMOKE = [("memory", i) for i in (4, 5, 6, 8, 9, 11, 12, 13, 15, 16, 25)] + \
        [("track", i) for i in (0, 1, 3, 4, 5, 6, 7, 9, 10, 11, 17, 18)] + \
        [("scan", i) for i in (0, 4, 9)] + [("saving", i) for i in (2, 3, 4)] + \
        [("args", i) for i in (5, 6, 14, 15, 16)]


def smoke_corpus(seed: int = DEFAULT_SEED) -> list[Case]:
    """A cheap subset (~40 cases, ~1 s each, none that builds or renders for long) for tests/test_fuzz_cli.py."""
    want: dict[str, set] = {}
    for cat, i in SMOKE:
        want.setdefault(cat, set()).add(i)
    n = {cat: max(ids) + 1 for cat, ids in want.items()}
    out = []
    for cat, ids in want.items():
        gen = GENERATORS[cat](n[cat], seed)
        out += [c for j, c in enumerate(gen) if j in ids]
    return out


# -------------------------------------------------------------------------------------------------- running
CTX: Context  # set by run_corpus (prepare() closures read it)


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT_BYTES, FILE_SIZE_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def shell_quote(arg) -> str:
    """One argument as bash would need it typed: control characters as $'\\n' escapes."""
    if isinstance(arg, bytes):
        return "$'" + "".join(chr(b) if 32 <= b < 127 and b not in b"'\\" else f"\\x{b:02x}" for b in arg) + "'"
    if all(c.isprintable() and ord(c) < 127 for c in arg):
        return shlex.quote(arg)
    out = []
    for c in arg:
        if c == "'" or c == "\\":
            out.append("\\" + c)
        elif 32 <= ord(c) < 127:
            out.append(c)
        elif ord(c) < 256:
            out.append(f"\\x{ord(c):02x}")
        else:
            out.append(f"\\u{ord(c):04x}")
    return "$'" + "".join(out) + "'"


def display(argv, stdout: str = "capture") -> str:
    text = "artisg --no-record " + " ".join(shell_quote(a) for a in argv)
    return text + {"capture": "", "devfull": " > /dev/full", "closed": " | true  # stdout closed before output",
                   "head1": " | head -c1"}[stdout]


def _loads_as_memory(path) -> bool:
    """Whether ``path`` is a whole memory file (the output a build published before a late signal)."""
    from artisg.errors import ArtisgError
    from artisg.memory import load_graph

    try:
        load_graph(path)
    except ArtisgError:
        return False
    return True


def _snapshot_file(p: Path):
    try:
        if p.is_dir():
            return ("dir", sorted((str(q.relative_to(p)), hashlib.sha256(q.read_bytes()).hexdigest())
                                  for q in p.rglob("*") if q.is_file()))
        return ("file", hashlib.sha256(p.read_bytes()).hexdigest())
    except OSError as exc:
        return ("error", str(exc))


def _listing(d: Path) -> set:
    try:
        return set(os.listdir(d))
    except OSError:
        return set()


PROGRESS = re.compile(r"(\[#*\s*\]|\beta\b|^\[\d+/\d+\]|^memory: |^run: )")
# Files third-party libraries keep in $TMPDIR on purpose: onnxruntime (the MiniLM encoder) writes a session id.
TMPDIR_ALLOWED = {".ses"}
JUNK = re.compile(r"(^\..*\.(tmp|old|partial)$)|(\.tmp$)|(^\..*\.tmp\.)")


def bad_control_chars(text: str) -> list[str]:
    found = sorted({c for c in text if unicodedata.category(c) == "Cc" or c in "\u2028\u2029"} - {"\n"})
    return [repr(c) for c in found]


def _traceback_cause(stderr: str) -> str:
    """'ExcType at file:function' of the last traceback on stderr."""
    lines = stderr.splitlines()
    start = max(i for i, line in enumerate(lines) if line.startswith("Traceback"))
    frames = [line.strip() for line in lines[start:] if line.strip().startswith('File "')]
    ours = [f for f in frames if any(s in f for s in ("/artisg/", "/robots/", "/executor/"))] or frames
    where = ""
    if ours:
        m = re.match(r'File "([^"]+)", line (\d+), in (.+)', ours[-1])
        if m:
            path = m.group(1)
            for root in ("/artisg/", "/robots/", "/executor/"):
                if root in path:
                    path = root.strip("/") + "/" + path.split(root, 1)[1]
                    break
            else:
                path = Path(path).name
            where = f" at {path}:{m.group(3)}"
    exc = ""
    for line in lines[start + 1:]:
        m = re.match(r"^([A-Za-z_][\w.]*(Error|Exception|Exit|Interrupt|Warning|error|Iteration))\b", line)
        if m:
            exc = m.group(1)
    return f"traceback {exc or '?'}{where}"


def judge(prep: Prepared, rc: int | None, stderr_b: bytes, elapsed: float, timed_out: bool, before: dict) -> list:
    """The problems of one run (empty: the case passed). Each is (cause, detail)."""
    problems = []
    stderr = stderr_b.decode("utf-8", errors="surrogateescape")
    allowed = set(OK_EXITS) | set(SIGNAL_EXITS)
    if prep.stdout in ("closed", "head1"):
        allowed.add(PIPE_EXIT)
    if prep.send_signal:
        allowed.add(128 + prep.send_signal[0])
    if timed_out:
        problems.append(("timeout", f"no exit within {elapsed:.0f} s"))
    if "Traceback (most recent call last)" in stderr:
        problems.append((_traceback_cause(stderr), ""))
    elif "MemoryError" in stderr:
        problems.append(("MemoryError", ""))
    m = re.search(r"^artisg[^\n]*: internal error: ([\w.]+)", stderr, re.M)
    if m:
        where = ""
        details = re.search(r"details: ([^)\n]+\.txt)", stderr)
        if details:
            try:
                text = Path(details.group(1)).read_text(errors="replace")
                if "Traceback" in text:
                    where = _traceback_cause(text).split(" at ", 1)[1:] or [""]
                    where = f" at {where[0]}" if where[0] else ""
            except OSError:
                pass
        problems.append((f"internal error {m.group(1)}{where}", ""))
    if "Exception ignored" in stderr:
        m = re.search(r"^(\w+Error)\b.*$", stderr[stderr.index("Exception ignored"):], re.M)
        problems.append((f"'Exception ignored' at exit ({m.group(1) if m else '?'})", ""))
    if rc is not None and not timed_out:
        if rc not in allowed:
            sig = ""
            if rc > 128:
                try:
                    sig = f" ({signal.Signals(rc - 128).name})"
                except ValueError:
                    pass
            problems.append((f"exit {rc}{sig}", ""))
        if rc == 2:
            body = stderr[:-1] if stderr.endswith("\n") else stderr
            lines = body.split("\n")
            if not body or len(lines) > 1:
                progress = all(PROGRESS.search(line) for line in lines[:-1]) and lines[-1].startswith("artisg")
                problems.append(("exit 2 after progress lines on stderr (the error is not the only line)" if progress
                                 else "exit 2 without exactly one stderr line", f"{len(lines)} lines"))
            elif not body.startswith("artisg"):
                problems.append(("exit 2 stderr line does not start with 'artisg'", ""))
            bad = bad_control_chars(body)
            if bad:
                problems.append(("raw control characters on stderr", ", ".join(bad)))
        if prep.expect_exit is not None and rc not in prep.expect_exit:
            problems.append((f"expected exit {sorted(prep.expect_exit)}, got {rc}", ""))
        if prep.expect_nonzero and rc == 0:
            problems.append(("exit 0 though the output could not be written", ""))
    if len(stderr_b) > MAX_STDERR_BYTES:
        problems.append(("stderr over 10 kB", f"{len(stderr_b)} bytes"))
    if prep.max_seconds is not None and elapsed > prep.max_seconds and not timed_out:
        problems.append((f"slower than {prep.max_seconds:.0f} s", f"{elapsed:.1f} s"))
    if rc != 0 or timed_out:
        for p, snap in before["protect"].items():
            if _snapshot_file(p) != snap and not (prep.protect_allows_new_memory and _loads_as_memory(p)):
                problems.append(("previous output changed by a failed command", str(p)))
    for p, (mode, rdev) in before["devnodes"].items():
        try:
            st = os.lstat(p)
            same = stat.S_ISCHR(st.st_mode) and st.st_rdev == rdev
        except OSError:
            same = False
        if not same:
            problems.append(("replaced a device node given as --out", str(p)))
    junk = []
    for d, names in before["watch"].items():
        for name in sorted(_listing(d) - names):
            p = d / name
            if JUNK.search(name) or (p.is_dir() and not p.is_symlink() and rc != 0):
                junk.append(str(p))
    tmp = before["tmpdir"]
    junk += [str(tmp / name) for name in sorted(_listing(tmp) - TMPDIR_ALLOWED)]
    if junk:
        problems.append(("temporary junk left", ", ".join(junk[:3])))
    logs = before.get("logs")
    runs = [name for name in (sorted(_listing(logs)) if logs is not None else [])
            if not re.match(r"error-.*\.txt$", name)]
    if runs:
        problems.append(("wrote to logs/ despite --no-record", ", ".join(runs[:3])))
    return problems


def run_case(case: Case, ctx: Context, default_timeout: float) -> Result:
    d = ctx.work / "cases" / case.id
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    home, tmp = d / "home", d / "tmp"
    home.mkdir()
    tmp.mkdir()
    try:
        prep = case.prepare(d)
    except Exception as exc:  # a bug of this script, not of artisg: reported as such
        import traceback

        detail = traceback.format_exc()
        return Result(case, "(not run)", None, 0.0, detail, [("fuzzer error while preparing the case",
                                                             f"{type(exc).__name__}: {exc}")])
    command = display(prep.argv, prep.stdout)
    if prep.skip:
        return Result(case, command, None, 0.0, "", [], skipped=prep.skip)
    before = {
        "protect": {Path(p): _snapshot_file(Path(p)) for p in prep.protect},
        "devnodes": {Path(p): ("chr", os.lstat(p).st_rdev) for p in prep.devnodes},
        "watch": {Path(w): _listing(Path(w)) for w in prep.watch},
        "tmpdir": tmp,
        "logs": home / "logs",
    }
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTISG_")}
    env.update(HOME=str(home), TMPDIR=str(tmp), ARTISG_NO_RECORD="1", ARTISG_CACHE=str(d / "cache"),
               ARTISG_LOGS=str(home / "logs"), XDG_CACHE_HOME=str(home / ".cache"), MUJOCO_GL="egl",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="0")
    argv = [sys.executable, "-m", "artisg", "--no-record", *prep.argv]
    timeout = min(prep.timeout or default_timeout, default_timeout)
    stdout_target, reader = subprocess.PIPE, None
    if prep.stdout == "devfull":
        stdout_target = open("/dev/full", "wb")  # only ever written to: a write there fails with ENOSPC
    elif prep.stdout in ("closed", "head1"):
        reader, stdout_target = os.pipe()
        if prep.stdout == "closed":
            os.close(reader)
            reader = None
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=d, env=env, stdin=subprocess.DEVNULL, stdout=stdout_target,
                            stderr=subprocess.PIPE, preexec_fn=_limits, start_new_session=True)
    if prep.stdout != "capture":
        if hasattr(stdout_target, "close"):
            stdout_target.close()
        else:
            os.close(stdout_target)
    timed_out = False
    try:
        if reader is not None:  # `| head -c1`: read one byte, then close the pipe
            ready, _, _ = select.select([reader], [], [], timeout)
            if ready:
                os.read(reader, 1)
            os.close(reader)
            reader = None
        if prep.send_signal:
            sig, delay = prep.send_signal
            try:
                proc.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=max(1.0, timeout - (time.monotonic() - t0)))
    except subprocess.TimeoutExpired:
        timed_out = True
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the case's own process group (start_new_session)
        except ProcessLookupError:
            pass
        _, stderr = proc.communicate()
    finally:
        if reader is not None:
            os.close(reader)
    elapsed = time.monotonic() - t0
    rc = proc.returncode
    if rc is not None and rc < 0:
        rc = 128 - rc
    problems = judge(prep, rc, stderr or b"", elapsed, timed_out, before)
    text = (stderr or b"").decode("utf-8", errors="backslashreplace")
    result = Result(case, command, None if timed_out else rc, elapsed, text, problems)
    result.note = prep.note
    return result


def first_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        return ""
    tb = [i for i, line in enumerate(lines) if line.startswith("Traceback")]
    ours = [line for line in lines if line.startswith("artisg")]
    line = lines[-1] if tb else ours[-1] if ours else lines[0]
    return line.encode("unicode_escape").decode("ascii")[:200]


def run_corpus(args) -> int:
    global CTX
    categories = [args.category] if args.category else list(CATEGORIES)
    cases = smoke_corpus(args.seed) if args.smoke else corpus(args.seed, args.cases, categories)
    if args.only:
        wanted = set(args.only)
        cases = [c for c in cases if c.id in wanted]
        missing = wanted - {c.id for c in cases}
        if missing:
            print(f"no such case(s) with these --seed/--cases/--category: {', '.join(sorted(missing))}",
                  file=sys.stderr)
            return 2
    rerun = f"{COMMAND} --seed {args.seed} " + ("--smoke" if args.smoke else f"--cases {args.cases}") + (
        f" --category {args.category}" if args.category and not args.smoke else "")
    if args.list:
        for c in cases:
            print(f"{c.id:14s} {c.kind}")
        return 0
    work = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="artisg-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    CTX = Context(work, Path(args.real_tracks))
    print(f"fuzz corpus: {len(cases)} cases, seed {args.seed}, work dir {work}", flush=True)
    results = execute(cases, CTX, args.timeout, verbose=not args.quiet, keep=args.keep)
    report = summarise(results, args, rerun)
    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(report, indent=1))
        print(f"report: {args.report}")
    failed = [r for r in results if not r.ok]
    if not args.keep and not failed:
        shutil.rmtree(work, ignore_errors=True)
    elif failed:
        print(f"inputs of the failing cases kept in {work / 'cases'}")
    return 1 if failed else 0


def execute(cases: list[Case], ctx: Context, timeout: float, verbose: bool = False, keep: bool = False) -> list:
    global CTX
    CTX = ctx
    results = []
    t0 = time.monotonic()
    for k, case in enumerate(cases):
        r = run_case(case, ctx, timeout)
        results.append(r)
        if r.ok and not keep:
            shutil.rmtree(ctx.work / "cases" / case.id, ignore_errors=True)
        if verbose:
            status = "skip" if r.skipped else ("ok  " if r.ok else "FAIL")
            print(f"[{k + 1:4d}/{len(cases)} {time.monotonic() - t0:6.0f}s] {status} {case.id} {case.kind} "
                  f"exit {r.exit} {r.seconds:.1f}s" + (f": {r.problems[0][0]}" if r.problems else ""), flush=True)
    return results


def summarise(results: list[Result], args, rerun: str) -> dict:
    cats: dict[str, dict] = {}
    for r in results:
        c = cats.setdefault(r.case.category, {"cases": 0, "failures": 0, "skipped": 0, "seconds": 0.0})
        c["cases"] += 1
        c["failures"] += 0 if r.ok else 1
        c["skipped"] += 1 if r.skipped else 0
        c["seconds"] += r.seconds
    print()
    print(f"{'category':10s} {'cases':>6s} {'failures':>9s} {'skipped':>8s} {'time':>8s}")
    for name, c in cats.items():
        print(f"{name:10s} {c['cases']:6d} {c['failures']:9d} {c['skipped']:8d} {c['seconds']:7.0f}s")
    total = sum(c["cases"] for c in cats.values())
    nfail = sum(c["failures"] for c in cats.values())
    print(f"{'total':10s} {total:6d} {nfail:9d}")
    causes: dict[str, list] = {}
    for r in results:
        if not r.ok:
            causes.setdefault(r.problems[0][0], []).append(r)
    if causes:
        print("\nfailures by cause:")
        for cause, rs in sorted(causes.items(), key=lambda kv: -len(kv[1])):
            ex = rs[0]
            print(f"  {len(rs):4d}  {cause}\n        e.g. {ex.case.id} ({ex.case.kind}): {ex.command}"
                  f"\n        exit {ex.exit}: {first_line(ex.stderr)}")
        print("\nfailures:")
        for r in results:
            if not r.ok:
                print(f"  {r.case.id} [{r.case.kind}] {r.note}\n    {r.command}\n    exit {r.exit}, "
                      f"{r.seconds:.1f} s: " + "; ".join(c + (f" ({d})" if d else "") for c, d in r.problems)
                      + f"\n    stderr: {first_line(r.stderr)}")
    print(f"\nrerun: {rerun}")
    if causes:
        ids = " ".join(r.case.id for r in results if not r.ok)
        print(f"rerun the failures: {rerun} --only {ids if len(ids) < 2000 else ids[:2000] + ' ...'}")
    return {
        "seed": args.seed, "cases": total, "failures": nfail, "rerun": rerun,
        "categories": cats,
        "causes": {cause: {"count": len(rs), "cases": [r.case.id for r in rs], "example": rs[0].command,
                           "example_stderr": first_line(rs[0].stderr)} for cause, rs in causes.items()},
        "results": [{"id": r.case.id, "category": r.case.category, "kind": r.case.kind,
                     "note": r.note, "command": r.command, "exit": r.exit,
                     "seconds": round(r.seconds, 2), "ok": r.ok, "skipped": r.skipped,
                     "problems": [{"cause": c, "detail": d} for c, d in r.problems],
                     "stderr_first_line": first_line(r.stderr)} for r in results],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"corpus seed (default {DEFAULT_SEED})")
    p.add_argument("--cases", type=int, default=DEFAULT_CASES,
                   help=f"cases over the chosen categories (default {DEFAULT_CASES})")
    p.add_argument("--category", choices=sorted(CATEGORIES), default=None, help="only this category")
    p.add_argument("--only", nargs="+", metavar="ID", help="only these case ids (e.g. memory-0042)")
    p.add_argument("--report", default=None, help="write the JSON report here")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                   help=f"per-case limit [s] (default {DEFAULT_TIMEOUT_S:.0f}; argument cases {ARG_TIMEOUT_S:.0f})")
    p.add_argument("--work-dir", default=None, help="where the inputs are made (default: a new temporary folder)")
    p.add_argument("--real-tracks", default=str(DEFAULT_REAL_TRACKS), help="folder of real track files to mutate")
    p.add_argument("--keep", action="store_true", help="keep every case's inputs (default: only failing ones)")
    p.add_argument("--smoke", action="store_true", help="only the quick subset that tests/test_fuzz_cli.py runs")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--quiet", action="store_true", help="no line per case")
    args = p.parse_args(argv)
    if args.cases < 1:
        p.error("--cases must be >= 1")
    if not args.timeout > 0:
        p.error("--timeout must be > 0")
    return run_corpus(args)


if __name__ == "__main__":
    sys.exit(main())
