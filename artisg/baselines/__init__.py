"""Baselines the paper compares ArtiSG against: articulation guessed without a demonstration."""

from artisg.baselines.static_inference import infer_articulation

__all__ = ["infer_articulation"]
