"""compare.json / compare.md / compare.html (self-contained: plots embedded)."""
from __future__ import annotations

import base64
import io

import numpy as np

from analysis.plots import plt

_COLS = (("h_err_at_100s_m", "h err @100 s [m]"), ("h_err_at_300s_m", "h err @300 s [m]"),
         ("h_err_at_600s_m", "h err @600 s [m]"), ("time_to_100m_s", "time to 100 m [s]"))
_FILTER_COLS = (("rms_h_m", "filter RMS h [m]"), ("smoothed_rms_h_m", "smoothed RMS h [m]"),
                ("rms_v_m", "filter RMS v [m]"), ("rms_yaw_deg", "RMS yaw [deg]"),
                ("nees_norm", "NEES / 9"), ("frac_in_95", "NEES in 95 %"),
                ("gnss_rejected", "GNSS rejected"))


def _cols(scheme: str):
    return _COLS if scheme == "free" else _FILTER_COLS


def outage_rows(summary: dict, meta: dict) -> list[tuple[str, str, list[str]]]:
    """(scheme, class, [max drift per outage]) for the outage table."""
    out = []
    for scheme, rows in summary.items():
        for imu, row in _ordered(rows, meta):
            if row.get("outages"):
                out.append((scheme, imu, [_fmt(o["max_h_drift_m"]) for o in row["outages"]]))
    return out


def _outage_heads(summary: dict) -> list[str]:
    for rows in summary.values():
        for row in rows.values():
            if row.get("outages"):
                return [f"{o['duration_s']:.0f} s from {o['start_s']:.0f} s"
                        + (f" ({o['n_sats']} satellites)" if o.get("kind") == "partial"
                           else " (no GNSS)") for o in row["outages"]]
    return []


def _ordered(rows: dict, meta: dict):
    """Rows in the order the user asked for the classes (nautical ... automotive)."""
    order = {name: i for i, name in enumerate(meta.get("imus", []))}
    return sorted(rows.items(), key=lambda kv: order.get(kv[0], len(order)))


def _fmt(stat: dict) -> str:
    if stat["mean"] is None:
        return "never" if stat.get("n", 0) == 0 else "-"
    return f"{stat['mean']:.3g} ± {stat['std']:.2g}"


def growth_figure(results: list[dict], title: str):
    fig, ax = plt.subplots(figsize=(10, 6), constrained_layout=True)
    colors = {}
    for r in results:
        if r["status"] != "ok":
            continue
        key = f"{r['imu']} ({r['scheme']})"
        c = colors.setdefault(key, f"C{len(colors) % 10}")
        t, h = np.array(r["curve"]["t_s"]), np.maximum(np.array(r["curve"]["h_m"]), 1e-4)
        ax.semilogy(t, h, color=c, lw=1.0, alpha=0.8, label=key if key not in
                    ax.get_legend_handles_labels()[1] else None)
    ax.axhline(100.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("horizontal position error [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title(title)
    return fig


def markdown(summary: dict, meta: dict, failed: list[dict]) -> str:
    """compare.md; user text (profile, aircraft, class names, reasons) escaped so it shows
    as text, never as markup or a broken table."""
    from analysis.nightly_report import md_escape as e

    lines = [f"# IMU class comparison: {e(meta['profile'])} on {e(meta['aircraft'])}", "",
             f"{meta['runs']} seed(s) per class; mean ± standard deviation over seeds. "
             "Free-inertial runs start from the true state; filter runs from the truth plus "
             "initial errors drawn from the filter's initial sigmas.", ""]
    for scheme, rows in summary.items():
        cols = _cols(scheme)
        lines += [f"## scheme: {scheme}", "",
                  "| class | " + " | ".join(h for _, h in cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for imu, row in _ordered(rows, meta):
            lines.append(f"| {e(imu)} | " + " | ".join(_fmt(row[k]) for k, _ in cols) + " |")
        lines.append("")
    heads = _outage_heads(summary)
    if heads:
        lines += ["## GNSS outages and partial visibility: maximum horizontal drift inside each window [m]", "",
                  "| scheme | class | " + " | ".join(heads) + " |",
                  "|---|---|" + "---|" * len(heads)]
        for scheme, imu, vals in outage_rows(summary, meta):
            lines.append(f"| {e(scheme)} | {e(imu)} | " + " | ".join(vals) + " |")
        lines.append("")
    if failed:
        lines += ["## failed runs", ""] + [
            f"- {e(f['imu'])} / {e(f['scheme'])} seed {f['seed']}: {e(f['reason'])}"
            for f in failed]
    return "\n".join(lines) + "\n"


def html_page(summary: dict, meta: dict, failed: list[dict], fig) -> str:
    """compare.html from templates/compare.html.j2 (autoescaped), the figure embedded."""
    from analysis.templating import render

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    schemes = [{"scheme": scheme, "heads": [h for _, h in _cols(scheme)],
                "rows": [(imu, [_fmt(row[k]) for k, _ in _cols(scheme)])
                         for imu, row in _ordered(rows, meta)]}
               for scheme, rows in summary.items()]
    return render("compare.html.j2", meta=meta, schemes=schemes,
                  outage_heads=_outage_heads(summary), outage_rows=outage_rows(summary, meta),
                  image_b64=base64.b64encode(buf.getvalue()).decode("ascii"), failed=failed)
