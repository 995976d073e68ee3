"""Benchmark recordings (``artisg eval graph``, ``artisg eval tracking``): per-case scores on the `case` timeline.

Entities of `record_graph_eval` (one case = one scene and seed, in the report's order):
    eval/graph/recall/<variant>, eval/graph/precision/<variant>, eval/graph/f1/<variant>
                                        Scalars per case: visible-element recall / precision / F1 (0..1)
    eval/graph/r_at_1/<variant>, eval/graph/r_at_5/<variant>
                                        Scalars per case: query recall at 1 and 5 (0..1)
    eval/graph/case                     TextLog per case: scene, seed, each variant's missed / false positives
    eval/graph/summary                  TextDocument: the suite's R / P / F1 / R@1 / R@5 per variant, static

Entities of `record_tracking_eval` (one case = one demonstrated element in one condition, report order):
    eval/tracking/t_err_cm/<method>, eval/tracking/theta_err_deg/<method>, eval/tracking/d_err_cm/<method>
                                        Scalars per case with a finite value: axis position error [cm],
                                        axis direction error [deg], revolute axis distance [cm]
    eval/tracking/type_ok/<method>      Scalars 0/1 per case: the joint type was right
    eval/tracking/case                  TextLog per case: element, kind, joint type, condition, failures
    eval/tracking/summary               TextDocument: the mean errors per method, condition and joint type, static
"""

from __future__ import annotations

import json
import math

import numpy as np

from artisg.recording.recorder import CASE, Recorder

GRAPH_CASE_SCORES = (("elements_visible", "recall"), ("elements_visible", "precision"), ("elements_visible", "f1"),
                     ("queries", "r_at_1"), ("queries", "r_at_5"))
TRACKING_CASE_SCORES = ("t_err_cm", "theta_err_deg", "d_err_cm")


def _number(v) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else math.nan


def _series(recorder: Recorder, path: str, values: list[float]) -> None:
    """Scalars on `case` at the cases with a finite value (none: nothing logged)."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    if ok.any():
        recorder.send_columns(path, CASE, np.flatnonzero(ok), recorder.rr.Scalars.columns(scalars=v[ok]))


def _summary(recorder: Recorder, path: str, title: str, table: dict) -> None:
    recorder.log(path, recorder.rr.TextDocument(f"# {title}\n\n```json\n{json.dumps(table, indent=2, default=str)}"
                                                f"\n```", media_type="text/markdown"), static=True)


def record_graph_eval(recorder: Recorder, report: dict) -> None:
    """Record an artisg.eval.graph_suite.run_graph_suite report ({"cases": [{"scene", "seed", "variants":
    {name: {"elements_visible": {recall, precision, f1}, "queries": {r_at_1, r_at_5}, "missed",
    "false_positives"}}}], "variants": {name: suite scores}, "settings"})."""
    if not recorder.enabled:
        return
    rr = recorder.rr
    cases = report.get("cases") or []
    variants = list(report.get("variants") or (cases[0]["variants"] if cases else []))
    for v in variants:
        scores = [c["variants"].get(v, {}) for c in cases]
        for group, key in GRAPH_CASE_SCORES:
            _series(recorder, f"eval/graph/{key}/{v}", [_number(s.get(group, {}).get(key)) for s in scores])
    lines = []
    for c in cases:
        parts = [f"{v}: missed {len(c['variants'][v].get('missed', []))}, false positives "
                 f"{len(c['variants'][v].get('false_positives', []))}" for v in variants if v in c["variants"]]
        lines.append(f"{c.get('scene')} seed {c.get('seed')}: " + "; ".join(parts))
    if lines:
        recorder.send_columns("eval/graph/case", CASE, np.arange(len(lines)), rr.TextLog.columns(text=lines))
    table = {v: {"elements": s.get("elements"), "elements_visible": s.get("elements_visible"),
                 "queries": s.get("queries")} for v, s in (report.get("variants") or {}).items()}
    _summary(recorder, "eval/graph/summary", "Graph benchmark", {"settings": report.get("settings"), **table})


def record_tracking_eval(recorder: Recorder, report: dict) -> None:
    """Record an artisg.eval.tracking_suite.run_tracking_suite report ({"cases": [{"index", "element_id",
    "object_kind", "joint_type", "condition", "scores": {method: {t_err_cm, theta_err_deg, d_err_cm,
    type_ok, error}}}], "methods": {method: {condition: summary}}, "settings"})."""
    if not recorder.enabled:
        return
    rr = recorder.rr
    cases = report.get("cases") or []
    methods = list(report.get("methods") or (cases[0]["scores"] if cases else []))
    for m in methods:
        scores = [c.get("scores", {}).get(m) or {} for c in cases]
        for key in TRACKING_CASE_SCORES:
            _series(recorder, f"eval/tracking/{key}/{m}", [_number(s.get(key)) for s in scores])
        _series(recorder, f"eval/tracking/type_ok/{m}",
                [float(bool(s["type_ok"])) if "type_ok" in s else math.nan for s in scores])
    lines = []
    for c in cases:
        failed = [f"{m}: {c['scores'][m]['error']}" for m in methods
                  if (c.get("scores", {}).get(m) or {}).get("error")]
        lines.append(f"case {c.get('index')} {c.get('element_id')} ({c.get('object_kind')}, {c.get('joint_type')}) "
                     f"{c.get('condition')}" + (": " + "; ".join(failed) if failed else ""))
    if lines:
        recorder.send_columns("eval/tracking/case", CASE, np.arange(len(lines)), rr.TextLog.columns(text=lines))
    _summary(recorder, "eval/tracking/summary", "Tracking benchmark",
             {"settings": report.get("settings"), "methods": report.get("methods")})
