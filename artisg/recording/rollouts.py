"""Rollouts recording: one summary recording, success and opening per case and method on the `case` timeline.

Entities:
    rollouts/success/<method>           Scalars 0/1 per case
    rollouts/opening_fraction/<method>  Scalars per case (cases that executed)
    rollouts/success_rate/<method>      Scalars: running success rate over the cases so far
    rollouts/case                       TextLog per case: kind, element, target, each method's outcome
    rollouts/summary                    TextDocument: success rate per method (static)
"""

from __future__ import annotations

import math

import numpy as np

from artisg.recording.recorder import CASE, Recorder


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def record_rollouts(recorder: Recorder, report: dict) -> None:
    """Record a rollouts report (artisg.eval.rollouts.run_rollouts: {"settings", "methods", "cases"}).

    Each entry of report["cases"] is {"case": {...}, "methods": {name: result dict with "success",
    "opening_fraction", "reason"}}; the case timeline counts them from 0.
    """
    if not recorder.enabled:
        return
    rr = recorder.rr
    cases = report.get("cases") or []
    methods = list(report.get("methods") or (cases[0]["methods"] if cases else []))
    idx = np.arange(len(cases))
    for m in methods:
        results = [c["methods"].get(m, {}) for c in cases]
        success = np.array([1.0 if r.get("success") else 0.0 for r in results])
        if len(cases):
            recorder.send_columns(f"rollouts/success/{m}", CASE, idx, rr.Scalars.columns(scalars=success))
            recorder.send_columns(f"rollouts/success_rate/{m}", CASE, idx,
                                  rr.Scalars.columns(scalars=np.cumsum(success) / (idx + 1)))
        frac = np.array([r.get("opening_fraction") if _finite(r.get("opening_fraction")) else np.nan for r in results])
        ok = np.isfinite(frac)
        if ok.any():
            recorder.send_columns(f"rollouts/opening_fraction/{m}", CASE, idx[ok], rr.Scalars.columns(scalars=frac[ok]))
    lines = []
    for c in cases:
        info = c.get("case", {})
        outcome = "; ".join(f"{m}: {'ok' if c['methods'].get(m, {}).get('success') else 'failed'}"
                            + ("" if c["methods"].get(m, {}).get("success")
                               else f" ({c['methods'].get(m, {}).get('reason')})") for m in methods)
        lines.append(f"case {info.get('index', len(lines))} {info.get('kind', '?')} {info.get('element_id', '')} "
                     f"{info.get('target', '')!r}: {outcome}")
    if lines:
        recorder.send_columns("rollouts/case", CASE, idx, rr.TextLog.columns(text=lines))
    rows = ["| method | successes | rate | 95 % interval |", "|---|---|---|---|"]
    for m, e in (report.get("methods") or {}).items():
        ci = e.get("ci95") or [None, None]
        rate = e.get("success_rate")
        rows.append(f"| {m} | {e.get('successes')}/{e.get('n')} | {'-' if rate is None else f'{100 * rate:.1f} %'} "
                    f"| {ci[0]}-{ci[1]} |")
    settings = report.get("settings", {})
    recorder.log("rollouts/summary", rr.TextDocument(f"# Rollouts\n\n{settings}\n\n" + "\n".join(rows),
                                                     media_type="text/markdown"), static=True)
