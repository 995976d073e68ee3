"""Evaluators: score perception and execution against simulator ground truth (they may read artisg.sim)."""
