"""``artisg build``: build the functional scene graph of a scan (objects, top-k frames, functional elements)."""

from __future__ import annotations

from pathlib import Path

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import MemoryFileError

SEGMENTERS = ("labels", "geometric")
SELECTIONS = ("topk", "random")  # mirrors artisg.graph.frame_selection.SELECTIONS without importing it
DEFAULT_K = 5


def add_parser(verbs) -> None:
    build = verbs.add_parser(
        "build", help="build a scene graph (objects, elements, edges) from a scan folder",
        description="Fuse a posed RGB-D scan, segment it into object nodes, select the top-k frames of each "
                    "object, detect functional elements (handles, knobs, buttons) in the object crops and "
                    "write the scene graph memory file (method: docs/graph_build.md).")
    build.add_argument("scan", type=Path, help="scan folder (format: docs/scan_format.md)")
    build.add_argument("--out", type=Path, required=True, help="memory file (.npz) to write; written atomically")
    build.add_argument("--segmenter", choices=SEGMENTERS, default=None,
                       help="'labels': read the scan's instance images (a trained instance segmenter's output); "
                            "'geometric': label-free planes + clustering (default: labels if the scan has "
                            "instance images, else geometric)")
    build.add_argument("--k", type=arguments.int_in(1, arguments.TOP_K_MAX), default=DEFAULT_K, help=f"frames per object (default {DEFAULT_K})")
    build.add_argument("--selection", choices=SELECTIONS, default="topk",
                       help="'topk' (contribution score) or 'random' (the ablation) (default topk)")
    build.add_argument("--seed", type=arguments.seed, default=0, help="seed of the random frame selection (default 0)")
    build.add_argument("--encoder", default="minilm",
                       help="text encoder for the open-vocabulary node features: minilm (default), hashing, or none")
    build.add_argument("--json", action="store_true", help="print one JSON document and no progress bar")
    add_record_options(build)
    build.set_defaults(run=_build)


def _build(args) -> int:
    from artisg.cli.main import print_json


    import numpy as np

    from artisg.atomic import check_output

    check_output(args.out, error=MemoryFileError)  # a folder that refuses the file fails now, not after the build

    from artisg.cli.graph_cmd import graph_document
    from artisg.graph.builder import build_graph
    from artisg.graph.segmenter import GeometricSegmenter, LabelReadingSegmenter
    from artisg.memory import save_graph
    from artisg.scan import load_scan

    from artisg.cli.run_record import finish_run, open_run
    from artisg.features import embed_graph, get_encoder
    from artisg.recording.graph import record_graph
    from artisg.recording.scan import record_scan

    encoder = None if args.encoder == "none" else get_encoder(args.encoder)  # fail on a bad name before the work
    scan = load_scan(args.scan)
    run, recorder = open_run(args, "build")
    name = args.segmenter or ("labels" if scan.has_instances else "geometric")
    segmenter = LabelReadingSegmenter() if name == "labels" else GeometricSegmenter()
    graph = build_graph(scan, segmenter=segmenter, k=args.k, selection=args.selection,
                        rng=np.random.default_rng(args.seed), progress=not args.json)
    graph.meta["builder"]["seed"] = args.seed
    if encoder is not None:
        embed_graph(graph, encoder)
    save_graph(graph, args.out)
    record_scan(recorder, scan, images=False, cloud=False)  # the camera path; images and cloud: the scan's run
    record_graph(recorder, graph, scan=scan)
    timing = graph.meta["timing_s"]
    doc = {"graph": str(args.out), "scan": str(args.scan), "segmenter": name, "k": args.k,
           "selection": args.selection, "seed": args.seed, "n_frames": len(scan),
           "n_objects": len(graph.objects), "n_elements": len(graph.elements),
           "timing_s": timing, **graph_document(graph)}
    finish_run(run, doc, summary=f"{len(graph.objects)} objects, {len(graph.elements)} elements -> {args.out}")
    if args.json:
        print_json(doc)
    else:
        print(f"scene graph: {len(graph.objects)} objects, {len(graph.elements)} elements "
              f"(segmenter {name}, {args.selection} k={args.k})")
        for obj in graph.objects.values():
            kids = ", ".join(f"{e.id} [{e.label}]" for e in graph.children(obj.id)) or "no elements"
            print(f"- {obj.id} [{obj.label}] {len(obj.points)} points: {kids}")
        total = sum(timing.values())
        print(f"built from {len(scan)} frames in {total:.1f} s ({total / len(scan) * 1000:.0f} ms/frame: "
              + ", ".join(f"{k} {v:.1f} s" for k, v in timing.items()) + f"); wrote {args.out}")
    return 0
