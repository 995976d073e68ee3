"""The one-shot memory builder: scan a simulated scene, build its graph, demonstrate its articulated elements, refine.

The simulator renders the scan and the demonstrations into folders; every later stage (build,
track, estimate, refine) reads only those folders, as it would on real recordings.
"""

from __future__ import annotations

import contextlib
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from artisg.atomic import scratch_dir
from artisg.errors import InputError
from artisg.memory import SceneGraph
from artisg.memory.refine import RefineDecision, RefineParams, refine_graph
from artisg.sim.demonstrator import DEFAULT_FPS, articulated_elements, demonstrate
from artisg.sim.ground_truth import ElementTruth
from artisg.sim.scanner import scan_scene
from artisg.sim.sensor_noise import SensorNoise
from artisg.sim.sim_scene import SimScene

# Random streams: (tag, seed[, element index]); the scan's tag is artisg.cli.scan_cmd's.
SCAN_RNG_TAG = 0x5CA7
DEMO_RNG_TAG = 0xDE30
DEFAULT_SCAN_FRAMES = 160
ELEMENT_SELECTIONS = ("articulated", "all")
SCRATCH_NAME = "artisg-memory"  # the scratch folder in the system temp folder: .artisg-memory.<pid>.<random>.tmp


@dataclass(frozen=True)
class MemoryBuild:
    """The outcome of build_memory.

    Attributes:
        graph: the refined scene graph (not yet saved).
        static_graph: the graph of the scan alone, before refinement.
        decisions: one RefineDecision per demonstration, in element order.
        demos: per demonstration: element id, folder, n_frames, n_measured, estimate_error.
        timings_s: seconds per stage ("scan", "build", "demonstrate", "track_refine").
        work_dir: where the scan and demo folders were written (None once removed).
    """

    graph: SceneGraph
    static_graph: SceneGraph
    decisions: tuple[RefineDecision, ...]
    demos: tuple[dict, ...]
    timings_s: dict = field(default_factory=dict)
    work_dir: Path | None = None


def select_elements(scene: SimScene, selection: Sequence[str] = ("articulated",)) -> tuple[ElementTruth, ...]:
    """The articulated elements a selection names: "articulated"/"all" (every element a demonstration can
    open), or element ids, element labels, object ids or object labels. Raises InputError on a name that
    matches nothing, listing the valid ones."""
    elements = articulated_elements(scene)
    objects = {o.id: o.label for o in scene.truth.objects}
    chosen: set[str] = set()
    for token in selection:
        if token in ELEMENT_SELECTIONS:
            hits = list(elements)
        else:
            hits = [e for e in elements if token in (e.id, e.label, e.object_id, objects.get(e.object_id))]
        if not hits:
            valid = sorted({*ELEMENT_SELECTIONS, *(e.id for e in elements), *(e.label for e in elements),
                            *(objects[e.object_id] for e in elements)})
            raise InputError(f"--elements {token!r} matches no articulated element of scene {scene.name!r}; "
                             f"valid: {', '.join(valid)}")
        chosen |= {e.id for e in hits}
    return tuple(e for e in elements if e.id in chosen)  # scene order, whatever the order asked


def object_to_demonstrate(scene: SimScene, target: str):
    """The articulated object (truth) the simulated person takes the text `target` to mean: the best
    MiniLM match of its label. Simulator side: it picks what the person demonstrates, not what the robot
    perceives (the robot resolves `target` in its own graph)."""
    from artisg.features import get_encoder

    objects = [o for o in scene.truth.objects if any(e.joint for e in o.elements)]
    if not objects:
        raise InputError(f"scene {scene.name!r} has no articulated object to open")
    enc = get_encoder("minilm")
    q = enc.encode([target])[0]
    labels = enc.encode([f"{o.label}" for o in objects])
    return objects[int(np.argmax(labels @ q))]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def record_demonstrations(scene: SimScene, root: str | Path, elements: Sequence[ElementTruth], *, seed: int = 0,
                          noise: SensorNoise = SensorNoise.default(), registration: str = "shared",
                          view: str = "dynamic", fps: float = DEFAULT_FPS, open_duration_s: float | None = None,
                          reuse: bool = False, progress: bool = True, log=None) -> list[Path]:
    """Render one demonstration of each element into ``root/NN_<element id>``, NN its index i among the scene's
    articulated elements; it is seeded (DEMO_RNG_TAG, seed, i), so an element's demonstration does not depend on
    which others are selected.

    With `reuse`, a demonstration folder already there is kept (the caller vouches that it was
    made with the same settings); a folder is only ever complete (demonstrate writes all-or-nothing).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    index = {e.id: i for i, e in enumerate(articulated_elements(scene))}
    folders = []
    for n, el in enumerate(elements):
        if log is not None:
            log(f"demonstrating {el.id} ({n + 1}/{len(elements)})")
        i = index[el.id]
        folder = root / f"{i:02d}_{_slug(el.id)}"
        folders.append(folder)
        if reuse and (folder / "demo.json").is_file():
            continue
        demonstrate(scene, folder, element_id=el.id, view=view, registration=registration,
                    rng=np.random.default_rng([DEMO_RNG_TAG, seed, i]), noise=noise, fps=fps,
                    open_duration_s=open_duration_s, progress=progress)
    return folders


def refine_with_demos(graph: SceneGraph, folders: Sequence[str | Path], *, params: RefineParams = RefineParams(),
                      encoder=None, progress: bool = False, log=None) -> tuple[SceneGraph, list[RefineDecision], list[dict]]:
    """Track each demonstration folder, estimate its joint and refine ``graph`` (reads only the folders).

    Returns (refined graph, decisions, per demo: folder, n_frames, n_measured, estimate_error).
    """
    from artisg.demo import load_demo
    from artisg.memory.evidence import evidence_from_demo

    evidence, demos = [], []
    for i, folder in enumerate(folders):
        if log is not None:
            log(f"tracking and estimating {Path(folder).name} ({i + 1}/{len(folders)})")
        demo = load_demo(folder)
        T_world_anchor = None
        if demo.registration == "anchor":
            from artisg.registration import anchor_pose_from_meta

            T_world_anchor = anchor_pose_from_meta(graph.meta, "the scan's graph")
        item = evidence_from_demo(demo, name=str(folder), T_world_anchor=T_world_anchor, progress=progress)
        evidence.append(item.evidence)
        demos.append({"folder": str(folder), "n_frames": item.n_frames, "n_measured": item.n_measured,
                      "estimate_error": item.estimate_error})
    graph, decisions = refine_graph(graph, evidence, params, encoder=encoder)
    return graph, decisions, demos


def build_memory(scene: SimScene, *, seed: int = 0, n_frames: int = DEFAULT_SCAN_FRAMES,
                 elements: Sequence[str] = ("articulated",), work_dir: str | Path | None = None,
                 encoder: str | None = "minilm", noise: SensorNoise = SensorNoise.default(),
                 registration: str = "shared", view: str = "dynamic", demo_fps: float = DEFAULT_FPS,
                 open_duration_s: float | None = None, refine_params: RefineParams = RefineParams(),
                 progress: bool = True, scratch_beside: str | Path | None = None) -> MemoryBuild:
    """Scan `scene`, build its graph, demonstrate each selected element once, track, estimate and refine.

    Folders: ``work_dir/scan`` and ``work_dir/demos/NN_<element>``. When `work_dir` is None they go to
    a scratch folder removed afterwards (also on KeyboardInterrupt): beside `scratch_beside` (the output
    path, so that it is on the output's disk) or in the system temp folder, named as artisg.atomic's
    temporaries so that the next run sweeps one a killed run left. Seeds: scan ``(SCAN_RNG_TAG, seed)`` (as
    ``artisg scan``). Demonstrations use `registration`
    ("shared": the demo's SLAM frame is the scan's; "anchor" needs the tracker to register to
    the scan frame). Demo i is seeded as in record_demonstrations. Progress per stage on stderr when `progress`.

    Raises:
        InputError: bad selection, frames, fps, registration or encoder name.
    """
    from artisg.features import embed_graph, get_encoder
    from artisg.graph.builder import build_graph
    from artisg.graph.segmenter import GeometricSegmenter, LabelReadingSegmenter
    from artisg.scan import load_scan

    chosen = select_elements(scene, elements)
    text_encoder = None if encoder is None else get_encoder(encoder)
    if work_dir is not None:
        root = Path(work_dir)
        if root.exists() and not root.is_dir():
            raise InputError(f"--work-dir {root} exists and is not a folder")
        if not root.parent.is_dir():
            raise InputError(f"--work-dir's parent {root.parent} does not exist")
        root.mkdir(exist_ok=True)

    def stage(text: str) -> None:
        if progress:
            sys.stderr.write(text + "\n")

    timings: dict[str, float] = {}
    with contextlib.ExitStack() as stack:  # the scratch folder goes on leaving, also on KeyboardInterrupt
        if work_dir is None:
            root = stack.enter_context(scratch_dir(scratch_beside, name=SCRATCH_NAME))
        t0 = time.perf_counter()
        stage(f"[1/4] scanning {scene.name} ({n_frames} frames)")
        scan_dir = scan_scene(scene, root / "scan", n_frames=n_frames, noise=noise,
                              rng=np.random.default_rng([SCAN_RNG_TAG, seed]), progress=progress)
        timings["scan"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        stage("[2/4] building the scene graph")
        scan = load_scan(scan_dir)
        segmenter = LabelReadingSegmenter() if scan.has_instances else GeometricSegmenter()
        static = build_graph(scan, segmenter=segmenter, rng=np.random.default_rng(seed), progress=progress)
        static.meta["builder"]["seed"] = seed
        if text_encoder is not None:
            embed_graph(static, text_encoder)
        timings["build"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        folders = record_demonstrations(scene, root / "demos", chosen, seed=seed, noise=noise,
                                        registration=registration, view=view, fps=demo_fps,
                                        open_duration_s=open_duration_s, progress=progress,
                                        log=lambda text: stage(f"[3/4] {text}"))
        timings["demonstrate"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        graph, decisions, demos = refine_with_demos(static, folders, params=refine_params, encoder=text_encoder,
                                                    log=lambda text: stage(f"[4/4] {text}"))
        for el, d in zip(chosen, demos):
            d["element"] = el.id
        graph.meta["refine"] = {"attach_distance_m": refine_params.attach_distance_m,
                                "n_demonstrations": len(folders), "registration": registration,
                                "demo_fps": demo_fps}
        timings["track_refine"] = time.perf_counter() - t0
    kept = None if work_dir is None else root
    return MemoryBuild(graph, static, tuple(decisions), tuple(demos), timings, kept)


__all__ = ["DEFAULT_SCAN_FRAMES", "ELEMENT_SELECTIONS", "MemoryBuild", "build_memory", "record_demonstrations",
           "refine_with_demos", "select_elements"]
