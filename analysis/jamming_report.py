"""Position error against J/S (the jammer windows of GnssConfig.jamming_js): per run a table
(metrics.json ``jamming``), across a comparison a markdown table and a plot per scheme
(``harness compare ... --gnss-jamming START:DUR:js=JS_DB`` or a ramp profile)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def js_table(err, jamming_js) -> list[dict]:
    """Per jammer window: J/S, start, duration, RMS and maximum horizontal error (m)."""
    h = err["h_m"]
    rows = []
    for start, dur, js in sorted(jamming_js):
        w = h[(h.index >= start) & (h.index < start + dur)].to_numpy(dtype=float)
        w = w[np.isfinite(w)]
        rows.append({"js_db": float(js), "start_s": float(start), "duration_s": float(dur),
                     "rms_h_m": float(np.sqrt(np.mean(w**2))) if len(w) else None,
                     "max_h_m": float(w.max()) if len(w) else None})
    return rows


def _by_scheme(results) -> dict:
    """{scheme: {js: [max_h of each run]}} of the successful runs with a jamming table."""
    out: dict = {}
    for r in results:
        if r.get("status") != "ok" or not r.get("jamming"):
            continue
        for row in r["jamming"]:
            if row["max_h_m"] is not None:
                out.setdefault(r["scheme"], {}).setdefault(row["js_db"], []).append(row["max_h_m"])
    return out


def js_markdown(results) -> str:
    """Scheme x J/S table of the maximum horizontal error (mean over runs), or '' if none."""
    data = _by_scheme(results)
    if not data:
        return ""
    js = sorted({j for d in data.values() for j in d})
    lines = ["## Horizontal error against J/S (max in each jammer window, m; mean over runs)",
             "", "| scheme | " + " | ".join(f"J/S {j:g} dB" for j in js) + " |",
             "|---" * (len(js) + 1) + "|"]
    for scheme, d in data.items():
        cells = [f"{np.mean(d[j]):.1f}" if j in d else "" for j in js]
        lines.append(f"| {scheme} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def js_figure(results, title: str):
    """Maximum horizontal error per jammer window against its J/S, one line per scheme."""
    data = _by_scheme(results)
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    for scheme, d in data.items():
        js = sorted(d)
        ax.semilogy(js, [max(np.mean(d[j]), 1e-3) for j in js], "o-", label=scheme)
    ax.set_xlabel("J/S [dB]")
    ax.set_ylabel("max horizontal error in the window [m]")
    ax.grid(alpha=0.3, which="both")
    if data:
        ax.legend()
    ax.set_title(title)
    return fig
