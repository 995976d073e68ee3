"""``artisg scene``: list the built-in scenes and render a picture of one."""

from __future__ import annotations

from pathlib import Path

from artisg.cli import arguments
from artisg.errors import InputError, SceneError

MAX_IMAGE_SIDE_PX = 4096


def add_parser(verbs) -> None:
    scene = verbs.add_parser("scene", help="list and render simulated scenes")
    sub = scene.add_subparsers(dest="scene_verb", metavar="SUBCOMMAND")
    sub.required = True

    ls = sub.add_parser("list", help="list the built-in scene families")
    ls.add_argument("--json", action="store_true", help='print {"scenes": [names...]}')
    ls.set_defaults(run=_list)

    render = sub.add_parser("render", help="render a picture of a scene from its overview camera")
    render.add_argument("scene", help="a built-in scene name (see 'artisg scene list') or a user MJCF file")
    render.add_argument("--seed", type=arguments.seed, default=0, help="scene seed (default 0)")
    render.add_argument("--out", type=Path, default=None, help="PNG to write (default logs/<scene>-seed<N>.png)")
    render.add_argument("--width", type=arguments.int_in(16, MAX_IMAGE_SIDE_PX), default=1280, help="image width [px] (default 1280)")
    render.add_argument("--height", type=arguments.int_in(16, MAX_IMAGE_SIDE_PX), default=960, help="image height [px] (default 960)")
    render.add_argument("--camera", default="overview", help="camera name in the scene (default overview)")
    render.add_argument("--json", action="store_true", help="print one JSON document")
    render.set_defaults(run=_render)


def check_scene_name(name: str, option: str = "SCENE") -> None:
    """Refuse a scene that is neither a built-in family nor a user MJCF file, before any work.

    Raises:
        SceneError: naming the scene and the valid families.
    """
    from artisg.sim.scene import SCENE_FAMILIES, scene_names

    if name in SCENE_FAMILIES or Path(name).is_file():
        return
    raise SceneError(f"{option}: unknown scene {name!r}; choose from {', '.join(scene_names())} "
                     f"or give a user MJCF file (docs/user_scenes.md)")


def _list(args) -> int:
    from artisg.cli.main import print_json
    from artisg.sim.scene import scene_names

    names = scene_names()
    if args.json:
        print_json({"scenes": list(names)})
    else:
        for name in names:
            print(name)
    return 0


def _render(args) -> int:
    from artisg.cli.main import print_json

    out = args.out
    if out is None:
        out = Path("logs") / f"{Path(args.scene).stem}-seed{args.seed}.png"
        out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out must be a .png file, got {out}")
    if not out.parent.is_dir():
        raise InputError(f"--out folder {out.parent} does not exist")

    from artisg.sim.render import render_scene, save_png
    from artisg.sim.scene import build_scene

    scene = build_scene(args.scene, seed=args.seed)
    image = render_scene(scene, camera=args.camera, width=args.width, height=args.height)
    save_png(out, image)
    labels = [obj.label for obj in scene.truth.objects]
    if args.json:
        print_json({"scene": args.scene, "seed": args.seed, "png": str(out), "objects": labels})
    else:
        print(f"{args.scene} (seed {args.seed}): {len(labels)} objects: {', '.join(labels)}")
        print(f"wrote {out}")
    return 0
