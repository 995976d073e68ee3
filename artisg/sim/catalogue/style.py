"""Random furniture and appliance looks: carcass, front and handle materials drawn from the palettes."""

from __future__ import annotations

from dataclasses import dataclass

from artisg.sim.catalogue import materials as mat
from artisg.sim.catalogue.builder import ObjectBuilder


@dataclass(frozen=True)
class Look:
    """Material names of an object: body (carcass), front (doors, drawer fronts), handle metal."""

    body: str
    front: str
    handle: str
    handle_metal: str


def furniture_look(b: ObjectBuilder) -> Look:
    """Wood or painted carcass, front in the same or a contrasting finish, metal handles."""
    rng = b.rng
    body_style = "wood" if rng.uniform() < 0.5 else "paint"
    _, body_rgb = mat.pick(rng, mat.WOODS if body_style == "wood" else mat.PAINTS)
    body = b.surface("body", body_style, body_rgb)
    if rng.uniform() < 0.5:
        front = body
    else:
        front_style = "paint" if body_style == "wood" else ("wood" if rng.uniform() < 0.5 else "paint")
        _, front_rgb = mat.pick(rng, mat.WOODS if front_style == "wood" else mat.PAINTS)
        front = b.surface("front", front_style, front_rgb)
    metal_name, metal_rgb = mat.pick(rng, mat.HANDLE_METALS)
    handle = b.material("handle", rgb=metal_rgb, specular=0.8, shininess=0.8)
    return Look(body=body, front=front, handle=handle, handle_metal=metal_name)


def appliance_look(b: ObjectBuilder, finishes: tuple[str, ...] = ("white", "stainless", "black", "silver")) -> Look:
    """Appliance shell in one finish (metal or plastic), bar handles in steel or matching colour."""
    rng = b.rng
    finish = finishes[int(rng.integers(len(finishes)))]
    rgb = mat.APPLIANCE[finish]
    style = "metal" if finish in ("stainless", "silver") else "plastic"
    body = b.surface("body", style, rgb)
    metal_name = "steel" if finish != "black" else "chrome"
    handle = b.material("handle", rgb=mat.HANDLE_METALS[metal_name], specular=0.8, shininess=0.8)
    return Look(body=body, front=body, handle=handle, handle_metal=metal_name)
