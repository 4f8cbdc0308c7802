"""Monte Carlo summaries of a campaign and regressions against a reference night.

A *group* is one (profile, aircraft, outage scenario, scheme, IMU class); its runs differ only
by their sensor and environment seeds. For every headline metric (and every metric named in
the matrix's [thresholds]) a group gets mean, standard deviation (ddof=1), min, max, the
number of runs that have the value and ``n_none``: runs whose value is null (for
``drift.time_to_100m_s``, never reached 100 m; for ``drift.h_err_at_100s_m``, flight shorter
than 100 s).

Regression rule: with ``better = "lower"`` the worsening is ``mean - ref_mean`` (for
``"higher"``, ``ref_mean - mean``); a metric regresses when the worsening exceeds both
``rel * |ref_mean|`` and ``abs``. ``failed_runs`` (the count of failed runs of the group) is a
metric too, so ``failed_runs = { abs = 0 }`` gates on any new failure.
"""
from __future__ import annotations

import math

import numpy as np

#: metric -> (column title, unit, better). The report's drift / filter / outage / NEES table.
HEADLINE: dict[str, tuple[str, str, str]] = {
    "drift.h_err_at_100s_m": ("h err @100 s", "m", "lower"),
    "drift.time_to_100m_s": ("time to 100 m", "s", "higher"),
    "position.rms_h_m": ("RMS h", "m", "lower"),
    "smoothed.position.rms_h_m": ("RMS h smoothed", "m", "lower"),
    "outages.max_h_drift_m": ("outage drift", "m", "lower"),
    "consistency.nees_mean": ("NEES mean", "", "lower"),
    "consistency.frac_in_95": ("frac in 95 %", "", "higher"),
}
GROUP_FIELDS = ("profile", "aircraft", "outage", "scheme", "imu")
_HIGHER_WORDS = ("time_to", "frac_in")


def default_better(metric: str) -> str:
    if metric in HEADLINE:
        return HEADLINE[metric][2]
    return "higher" if any(w in metric for w in _HIGHER_WORDS) else "lower"


def flat_metrics(m: dict) -> dict[str, float | None]:
    """metrics.json -> {dotted name: number or None}; lists of outages become
    ``outages.<i>.<key>`` plus the run's worst ``outages.max_h_drift_m``."""
    out: dict[str, float | None] = {}

    def walk(prefix: str, x) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                walk(f"{prefix}{k}.", v)
        elif isinstance(x, list):
            for i, v in enumerate(x):
                if isinstance(v, dict):
                    walk(f"{prefix}{i}.", v)
        elif x is None:
            out[prefix[:-1]] = None
        elif isinstance(x, (int, float)) and not isinstance(x, bool):
            out[prefix[:-1]] = float(x)

    walk("", m)
    for head in ("", "smoothed."):
        outs = (m.get("smoothed", {}) if head else m).get("outages")
        if isinstance(outs, list) and outs:
            vals = [o.get("max_h_drift_m") for o in outs if isinstance(o, dict)]
            vals = [v for v in vals if v is not None]
            out[f"{head}outages.max_h_drift_m"] = max(vals) if vals else None
    for k in ("seed", "env_seed", "duration_s"):
        out.pop(k, None)
    return out


def group_label(key: dict) -> str:
    return "/".join(str(key[f]) for f in GROUP_FIELDS)


def stat(values) -> dict:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    n_none = sum(v is None for v in values)
    if not vals:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0, "n_none": n_none}
    a = np.asarray(vals, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max()), "n": int(a.size), "n_none": n_none}


def summarize(records: list[dict], extra_metrics=()) -> dict:
    """{group label: {key fields, n_ok, n_failed, reasons, metrics: {name: stat}}}; groups
    sorted by label, so the summary of the same runs is always the same."""
    names = list(HEADLINE) + [m for m in extra_metrics if m not in HEADLINE]
    by_group: dict[str, list[dict]] = {}
    for r in records:
        by_group.setdefault(group_label(r["key"]), []).append(r)
    out = {}
    for label in sorted(by_group):
        rs = by_group[label]
        ok = [r for r in rs if r["status"] == "ok"]
        flats = [flat_metrics(r["metrics"]) for r in ok]
        g = {f: rs[0]["key"][f] for f in GROUP_FIELDS}
        g.update({"n_ok": len(ok), "n_failed": len(rs) - len(ok),
                  "reasons": sorted({r.get("reason") or "" for r in rs if r["status"] != "ok"}),
                  "metrics": {}})
        for name in names:
            if any(name in f for f in flats):
                g["metrics"][name] = stat([f.get(name) for f in flats])
        if ok:
            g["duration_s"] = float(np.mean([r["metrics"].get("duration_s", 0.0) for r in ok]))
        out[label] = g
    return out


def _value(group: dict, metric: str):
    if metric == "failed_runs":
        return float(group["n_failed"])
    s = group["metrics"].get(metric)
    return None if s is None else s["mean"]


def regressions(current: dict, reference: dict, thresholds, against: str) -> list[dict]:
    """Every (group, threshold metric) compared with ``reference``; ``regressed`` is True
    where the worsening exceeds the threshold. Groups missing on either side are listed
    with ``note`` and never regress."""
    out = []
    for label, g in current.items():
        ref = reference.get(label)
        for t in thresholds:
            row = {"group": label, "metric": t.metric, "against": against, "value": None,
                   "reference": None, "change": None, "limit": None, "regressed": False,
                   "note": ""}
            if ref is None:
                row["note"] = "no reference group"
                out.append(row)
                continue
            cur, old = _value(g, t.metric), _value(ref, t.metric)
            row.update(value=cur, reference=old)
            if cur is None or old is None:
                if t.metric in g["metrics"] or t.metric in ref.get("metrics", {}):
                    row["note"] = _none_note(g, ref, t)
                    row["regressed"] = row["note"].startswith("worse")
                    out.append(row)
                continue
            worse = (cur - old) if t.better == "lower" else (old - cur)
            limit = max(t.rel * abs(old), t.abs)
            row.update(change=cur - old, limit=limit, regressed=bool(worse > limit))
            out.append(row)
    return out


def _none_note(g: dict, ref: dict, t) -> str:
    """One side has only null values: for "higher is better" metrics such as time to 100 m
    a null means "never reached", the best outcome."""
    cur_none = g["metrics"].get(t.metric, {}).get("n", 0) == 0
    ref_none = ref.get("metrics", {}).get(t.metric, {}).get("n", 0) == 0
    if cur_none and ref_none:
        return "no values on either side"
    if t.better == "higher":
        return "better: now never reached" if cur_none else "worse: now reached"
    return "no value now" if cur_none else "no reference value"
