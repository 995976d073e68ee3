"""Scene families (kitchen, pantry, tabletop) and single-object rooms: seeded layouts of catalogue objects.

Each family takes a ``np.random.Generator`` and returns a ``Layout``; units run
along the back wall (+y), face the room (-y) and leave the floor in front free
for a person and a robot base. Metres.
"""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue import ObjectAsset, build_object
from artisg.sim.layout import COUNTER_OVERHANG, UNIT_GAP, WALL_GAP, Layout
from artisg.sim.room import Room, Wall

COUNTER_SLAB = 0.04  # counter thickness [m]
COUNTER_BACK_GAP = 0.03  # appliances on a counter stand this far off the wall [m]
WALL_CABINET_BOTTOM = (1.42, 1.50)  # mounting height of wall cabinets [m]
WALL_CABINET_TOP_MAX = 2.25  # [m]
WALL_CABINET_WIDTH = (0.4, 0.8)  # [m]
STOVE_CLEARANCE = 0.05  # no wall cabinet within this of the stove's sides [m]
ANCHOR_HEIGHT = 1.30  # anchor centre on the back wall, in the free margin left of the units [m]
MAX_KITCHEN_OBJECTS = 9
MIN_KITCHEN_OBJECTS = 6
TALL_UNIT_HEIGHT = 1.2  # units taller than this (refrigerators) get TALL_UNIT_GAP to their neighbours [m]
TALL_UNIT_GAP = 0.05  # [m]
COUNTER_SIDE_GAP = 0.05  # around appliances standing on a counter [m]
TABLE_FRONT_MARGIN = (0.08, 0.15)  # table front edge to the fronts of the objects on it [m]
# Kinds whose front flips down and out about its bottom edge: they stand with that front at their
# support's front edge (FRONT_EDGE_SETBACK_M behind it), so the open flap hangs over the edge, as a
# drop-front box on a shelf must. Set back further, the flap comes down onto the counter or table and
# its handle ends up between the two, where no hand (human or robot) holding it could be.
FRONT_EDGE_KINDS = frozenset({"flip_box"})
FRONT_EDGE_SETBACK_M = 0.005


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _build(kind: str, rng: np.random.Generator, **dims) -> ObjectAsset:
    """Build from a child stream, so each object's draws do not shift the layout's or other objects'."""
    return build_object(kind, rng.spawn(1)[0], **dims)


def _gap(a: ObjectAsset, b: ObjectAsset) -> float:
    """Side gap between neighbouring units: wider next to tall ones, whose deeper doors a neighbour's door hits."""
    return TALL_UNIT_GAP if max(a.height, b.height) > TALL_UNIT_HEIGHT else UNIT_GAP


def _run_length(assets: list[ObjectAsset]) -> float:
    return sum(a.width for a in assets) + sum(_gap(a, b) for a, b in zip(assets, assets[1:]))


def _run(layout: Layout, wall: Wall, s0: float, assets: list[ObjectAsset]) -> list[tuple[str, float, float]]:
    """Place floor units side by side from `s0` along `wall`; returns (id, s_left, s_right) of each."""
    out, s = [], s0
    for k, a in enumerate(assets):
        oid = layout.on_wall(wall, s, a)
        out.append((oid, s, s + a.width))
        s += a.width + (_gap(a, assets[k + 1]) if k + 1 < len(assets) else 0.0)
    return out


def counter_depth(unit_depth_m: float) -> float:
    """Wall to counter front edge [m] over under-counter units `unit_depth_m` deep."""
    return WALL_GAP + unit_depth_m + COUNTER_OVERHANG


def _counters(layout: Layout, wall: Wall, units: list[tuple[str, float, float]], under_counter: set[str],
              depth: float, top: float) -> list[tuple[float, float]]:
    """Counter slabs over consecutive under-counter units; returns their (s0, s1) spans."""
    spans, cur = [], None
    for oid, s0, s1 in units:
        if oid in under_counter:
            cur = (cur[0], s1) if cur is not None else (s0, s1)
        elif cur is not None:
            spans.append(cur)
            cur = None
    if cur is not None:
        spans.append(cur)
    for s0, s1 in spans:
        layout.add_counter(wall, s0, s1, counter_depth(depth), top - COUNTER_SLAB, top)
    return spans


def _counter_need(assets: list[ObjectAsset]) -> float:
    """Counter length that `assets` need side by side, with COUNTER_SIDE_GAP around each [m]."""
    return sum(a.width for a in assets) + COUNTER_SIDE_GAP * (len(assets) + 1)


def _on_counter(layout: Layout, wall: Wall, rng, spans: list[tuple[float, float]], assets: list[ObjectAsset],
                top: float, counter_depth_m: float) -> None:
    """Put `assets` side by side, in random spacing, on one counter span long enough for all of them.

    They stand COUNTER_BACK_GAP off the wall, except FRONT_EDGE_KINDS: at the counter's front edge
    (`counter_depth_m` from the wall).
    """
    need = _counter_need(assets)
    fits = [sp for sp in spans if sp[1] - sp[0] >= need]
    if not fits:
        raise RuntimeError(f"layout bug: no counter span of {need:.2f} m among {spans}")
    s0, s1 = fits[int(rng.integers(len(fits)))]
    cuts = np.sort(rng.uniform(0.0, (s1 - s0) - need, size=len(assets)))
    s = s0 + COUNTER_SIDE_GAP
    for a, extra in zip(assets, np.diff(np.concatenate([[0.0], cuts]))):
        s += float(extra)
        back_gap = (counter_depth_m - a.depth - FRONT_EDGE_SETBACK_M if a.kind in FRONT_EDGE_KINDS
                    else COUNTER_BACK_GAP)
        layout.on_wall(wall, s, a, z=top, back_gap=back_gap, support="counter")
        s += a.width + COUNTER_SIDE_GAP


def _wall_cabinets(layout: Layout, wall: Wall, rng, spans: list[tuple[float, float]], n: int) -> None:
    """Hang up to `n` wall cabinets over the given spans along `wall`."""
    z = _u(rng, *WALL_CABINET_BOTTOM)
    placed = 0
    for s0, s1 in spans:
        s = s0
        while placed < n and s1 - s >= WALL_CABINET_WIDTH[0]:
            width = min(_u(rng, *WALL_CABINET_WIDTH), s1 - s)
            height = min(_u(rng, 0.4, 0.6), WALL_CABINET_TOP_MAX - z)
            a = _build("wall_cabinet", rng, width=width, height=height)
            layout.on_wall(wall, s, a, z=z, support="wall")
            s += width + UNIT_GAP
            placed += 1


def _span_minus(span: tuple[float, float], holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The parts of interval `span` outside every interval in `holes`."""
    out = [span]
    for h0, h1 in holes:
        nxt = []
        for a, b in out:
            if h1 <= a or h0 >= b:
                nxt.append((a, b))
                continue
            if h0 > a:
                nxt.append((a, h0))
            if h1 < b:
                nxt.append((h1, b))
        out = nxt
    return out


def kitchen(rng: np.random.Generator) -> Layout:
    """Counter run on the back wall (stove, cabinets, drawers, dishwasher), fridge at one end, wall cabinets, microwave.

    6 to 9 objects.
    """
    top = _u(rng, 0.88, 0.92)
    depth = _u(rng, 0.56, 0.62)
    pool = ["cabinet", "drawer", "cabinet", "drawer", "dishwasher"]
    others = [pool[i] for i in rng.choice(len(pool), size=int(rng.integers(2, 5)), replace=False)]
    base_kinds = [str(k) for k in rng.permutation(others + ["stove"])]
    base = [_build(k, rng, depth=depth, height=top if k == "stove" else top - COUNTER_SLAB)
            for k in base_kinds]
    fridge = _build("refrigerator", rng)
    fridge_left = rng.uniform() < 0.5
    microwave = _build("microwave", rng)
    k = base_kinds.index("stove")
    left, right = base[:k], base[k + 1:]
    if max(_run_length(left), _run_length(right)) < _counter_need([microwave]):
        base = base[:k] + base[k + 1:] + [base[k]]  # the stove would split the counter too short: move it to the end
    run = [fridge] + base if fridge_left else base + [fridge]
    m_left, m_right = _u(rng, 0.35, 0.9), _u(rng, 0.35, 0.9)
    room = Room(m_left + _run_length(run) + m_right, _u(rng, 3.4, 4.2))
    layout = Layout(room)
    back = room.wall("back")
    units = _run(layout, back, m_left, run)
    base_units = [u for u in units if not u[0].startswith("refrigerator")]
    under = {u[0] for u in base_units if not u[0].startswith("stove")}
    spans = _counters(layout, back, units, under, depth, top)
    _on_counter(layout, back, rng, spans, [microwave], top, counter_depth(depth))
    stove = next(u for u in base_units if u[0].startswith("stove"))
    free = _span_minus((base_units[0][1], base_units[-1][2]),
                       [(stove[1] - STOVE_CLEARANCE, stove[2] + STOVE_CLEARANCE)])
    n_wall = min(max(int(rng.integers(1, 4)), MIN_KITCHEN_OBJECTS - len(layout.items)),
                 MAX_KITCHEN_OBJECTS - len(layout.items))
    _wall_cabinets(layout, back, rng, free, n_wall)
    layout.anchor = ("back", m_left / 2, ANCHOR_HEIGHT)
    return layout


def pantry(rng: np.random.Generator) -> Layout:
    """Office pantry: fridge, sliding-door cabinet and drawers under a counter that holds a microwave and a flip box;
    wall cabinets above."""
    top = _u(rng, 0.88, 0.92)
    depth = _u(rng, 0.50, 0.60)
    kinds = ["sliding_door", "drawer"] + (["cabinet"] if rng.uniform() < 0.5 else [])
    base = [_build(str(k), rng, depth=depth, height=top - COUNTER_SLAB) for k in rng.permutation(kinds)]
    fridge = _build("refrigerator", rng)
    on_counter = [_build("microwave", rng), _build("flip_box", rng)]
    on_counter = [on_counter[i] for i in rng.permutation(2)]
    fridge_left = rng.uniform() < 0.5
    run = [fridge] + base if fridge_left else base + [fridge]
    m_left, m_right = _u(rng, 0.35, 0.9), _u(rng, 0.35, 0.9)
    room = Room(m_left + _run_length(run) + m_right, _u(rng, 3.2, 4.0))
    layout = Layout(room)
    back = room.wall("back")
    units = _run(layout, back, m_left, run)
    base_units = [u for u in units if not u[0].startswith("refrigerator")]
    spans = _counters(layout, back, units, {u[0] for u in base_units}, depth, top)
    _on_counter(layout, back, rng, spans, on_counter, top, counter_depth(depth))
    _wall_cabinets(layout, back, rng, spans, int(rng.integers(1, 3)))
    layout.anchor = ("back", m_left / 2, ANCHOR_HEIGHT)
    return layout


def tabletop(rng: np.random.Generator) -> Layout:
    """A table against the back wall with small objects: microwave, small drawer chest, flip box, small cabinet."""
    kinds = [str(k) for k in rng.permutation(["microwave", "drawer", "flip_box", "cabinet"])]
    small = {
        "drawer": lambda: dict(width=_u(rng, 0.30, 0.45), depth=_u(rng, 0.30, 0.36), height=_u(rng, 0.22, 0.36)),
        "cabinet": lambda: dict(width=_u(rng, 0.30, 0.40), depth=_u(rng, 0.30, 0.35), height=_u(rng, 0.30, 0.45)),
    }
    assets = [_build(k, rng, **(small[k]() if k in small else {})) for k in kinds]
    gaps = [_u(rng, 0.08, 0.15) for _ in assets[1:]]
    edge = 0.08
    table_w = sum(a.width for a in assets) + sum(gaps) + 2 * edge
    table = _build("table", rng, width=table_w, depth=_u(rng, 0.75, 0.9))
    margin = _u(rng, 0.8, 1.4)
    room = Room(table_w + 2 * margin, _u(rng, 3.0, 3.6))
    layout = Layout(room)
    back = room.wall("back")
    table_gap = 0.02
    layout.on_wall(back, margin, table, back_gap=table_gap)
    s = margin + edge
    for a, g in zip(assets, gaps + [0.0]):
        # Near the table's front edge, so that a robot standing at the table reaches them.
        front_margin = _u(rng, *TABLE_FRONT_MARGIN)  # drawn for every object: the seeded stream stays the same
        back_gap = table_gap + table.depth - a.depth - (FRONT_EDGE_SETBACK_M if a.kind in FRONT_EDGE_KINDS
                                                             else front_margin)
        layout.on_wall(back, s, a, z=table.height, back_gap=back_gap, support="table")
        s += a.width + g
    layout.anchor = ("back", margin / 2, ANCHOR_HEIGHT)
    return layout


def single_object(kind: str, rng: np.random.Generator, **dims) -> Layout:
    """One catalogue object against the back wall of a 3 m x 3 m room (wall cabinets hung at 1.45 m)."""
    asset = build_object(kind, rng, **dims)
    room = Room(max(3.0, asset.width + 2.0), 3.0)
    layout = Layout(room)
    hung = kind == "wall_cabinet"
    layout.on_wall(room.wall("back"), (room.length_x - asset.width) / 2, asset, z=1.45 if hung else 0.0,
                   support="wall" if hung else "floor")
    return layout


FAMILIES = {"kitchen": kitchen, "pantry": pantry, "tabletop": tabletop}
