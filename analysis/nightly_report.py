"""The nightly accuracy report: index.html (self-contained: CSS inline, figures as base64
PNG data URIs, no script, nothing fetched), summary.md and summary.json.

``report`` (built by harness.campaign.nightly) holds: ``meta`` (matrix, campaign,
provenance), ``groups`` (harness.campaign.summary.summarize), ``comparisons`` (previous night
and pinned baseline: {"campaign": ..., "rows": [...]}), ``trends`` ({metric: [history rows]})
and ``failed`` (failed runs). ``results`` are the finished runs ({"record", "curve"}) for the
figures. Every piece of user text (profile and matrix names, notes, failure reasons) is
escaped.
"""
from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from analysis.plots import plt
from harness.campaign.summary import HEADLINE

_SPARK = "▁▂▃▄▅▆▇█"
_CSS = ("body{font-family:sans-serif;margin:2em;max-width:1300px}"
        "table{border-collapse:collapse;margin:0.5em 0 1.5em}"
        "td,th{border:1px solid #999;padding:3px 7px;text-align:right;font-size:13px}"
        "th:first-child,td:first-child,td.l{text-align:left}"
        "tr.regressed td{background:#f8c9c4;font-weight:bold}"
        ".bad{background:#f8c9c4;border:2px solid #c0392b;padding:0.6em}"
        ".good{background:#d5f0d5;border:1px solid #2e7d32;padding:0.6em}"
        "img{max-width:100%;border:1px solid #ccc;margin:0.3em 0}"
        "pre{background:#f4f4f4;padding:0.5em;white-space:pre-wrap}")


# ------------------------------------------------------------------------ formatting
def fmt_stat(s: dict | None, metric: str = "") -> str:
    """'mean ± std' over the Monte Carlo runs; 'never' for runs whose value is null."""
    if s is None:
        return ""
    never = "never" if metric.endswith("time_to_100m_s") else "n/a"
    if s["n"] == 0:
        return never
    text = f"{s['mean']:.3g} ± {s['std']:.2g}"
    if s.get("n_none"):
        text += f" ({s['n_none']} {never})"
    return text


def _num(x) -> str:
    if x is None:
        return ""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def _wall(meta: dict) -> str:
    total = meta.get("total_wall_s", meta["wall_s"])
    if abs(total - meta["wall_s"]) < 0.5:
        return f"{total:.0f} s wall"
    return f"{total:.0f} s wall over all attempts (this one {meta['wall_s']:.0f} s)"


def md_escape(text) -> str:
    """User text inside a markdown table cell: no HTML, no cell breaks."""
    return (html.escape(str(text), quote=False).replace("|", "\\|")
            .replace("\n", " ").replace("`", "\\`"))


def sparkline(values) -> str:
    v = [x for x in values if x is not None]
    if not v:
        return ""
    lo, hi = min(v), max(v)
    span = hi - lo
    return "".join(" " if x is None else _SPARK[0 if span <= 0 else
                   min(7, int((x - lo) / span * 7.999))] for x in values)


def _columns(groups: list[dict]) -> list[str]:
    return [m for m in HEADLINE if any(m in g["metrics"] for g in groups)]


def _title(metric: str) -> str:
    name, unit, _ = HEADLINE.get(metric, (metric, "", ""))
    return f"{name} [{unit}]" if unit else name


def _tables(groups: dict) -> list[tuple[str, list[dict]]]:
    """One table per (profile, aircraft, outage scenario), rows (scheme, class) in order."""
    from harness.sensors.presets import CLASS_NAMES

    rank = {n: i for i, n in enumerate(CLASS_NAMES)}
    out: dict[str, list[dict]] = {}
    for g in groups.values():
        out.setdefault(f"{g['profile']} on {g['aircraft']}, outages: {g['outage']}", []).append(g)
    return [(k, sorted(v, key=lambda g: (g["scheme"], rank.get(g["imu"], 99), g["imu"])))
            for k, v in out.items()]


# ------------------------------------------------------------------------- figures
def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _by(results: list[dict], *fields) -> dict:
    out: dict = {}
    for r in results:
        if r["record"]["status"] == "ok" and r.get("curve") is not None:
            out.setdefault(tuple(r["record"]["key"][f] for f in fields), []).append(r)
    return out


def _order(imus) -> list[str]:
    from harness.sensors.presets import CLASS_NAMES

    rank = {n: i for i, n in enumerate(CLASS_NAMES)}
    return sorted(set(imus), key=lambda x: (rank.get(x, 99), x))


def growth_figure(results: list[dict], profile: str, aircraft: str):
    """Horizontal error vs time: Monte Carlo mean per class (band: min to max over runs),
    one panel per scheme, one line style per outage scenario."""
    sel = [r for r in results if (r["record"]["key"]["profile"], r["record"]["key"]["aircraft"])
           == (profile, aircraft)]
    groups = _by(sel, "scheme", "imu", "outage")
    schemes = sorted({k[0] for k in groups})
    outages = sorted({k[2] for k in groups})
    imus = _order(k[1] for k in groups)
    fig, axs = plt.subplots(1, max(1, len(schemes)), figsize=(max(8, 6 * len(schemes)), 4.6),
                            squeeze=False, constrained_layout=True)
    for ax, scheme in zip(axs[0], schemes):
        for i, imu in enumerate(imus):
            for j, outage in enumerate(outages):
                rs = groups.get((scheme, imu, outage))
                if not rs:
                    continue
                n = min(len(r["curve"]) for r in rs)
                t = rs[0]["curve"].index.to_numpy()[:n]
                h = np.maximum(np.vstack([r["curve"].h_m.to_numpy()[:n] for r in rs]), 1e-4)
                ax.semilogy(t, h.mean(axis=0), color=f"C{i % 10}", ls=("-", "--", ":", "-.")[j % 4],
                            lw=1.3, label=f"{imu}" + (f" ({outage})" if len(outages) > 1 else ""))
                if len(rs) > 1:
                    ax.fill_between(t, h.min(axis=0), h.max(axis=0), color=f"C{i % 10}", alpha=0.12)
        ax.axhline(100.0, color="k", ls=":", lw=0.8)
        ax.set_title(f"{scheme}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("horizontal error [m]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"error growth: {profile} on {aircraft} (mean over seeds, band min-max)")
    return fig


def outage_figure(groups: dict):
    """Worst horizontal drift inside a GNSS outage, mean ± std over runs, per class."""
    rows = [g for g in groups.values() if g["metrics"].get("outages.max_h_drift_m", {}).get("n")]
    if not rows:
        return None
    imus = _order(g["imu"] for g in rows)
    series = sorted({(g["profile"], g["aircraft"], g["outage"], g["scheme"]) for g in rows})
    fig, ax = plt.subplots(figsize=(11, 4.5), constrained_layout=True)
    width = 0.8 / len(series)
    for j, s in enumerate(series):
        means, errs = [], []
        for imu in imus:
            g = next((g for g in rows if (g["profile"], g["aircraft"], g["outage"], g["scheme"],
                                          g["imu"]) == (*s, imu)), None)
            st = g["metrics"]["outages.max_h_drift_m"] if g else None
            means.append(st["mean"] if st and st["n"] else np.nan)
            errs.append(st["std"] if st and st["n"] else 0.0)
        x = np.arange(len(imus)) + (j - (len(series) - 1) / 2) * width
        ax.bar(x, np.maximum(means, 1e-4), width, yerr=errs, capsize=2,
               label=f"{s[0]}/{s[2]}/{s[3]}")
    ax.set_xticks(np.arange(len(imus)), imus)
    ax.set_yscale("log")
    ax.set_ylabel("max horizontal drift in outage [m]")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=7)
    ax.set_title("GNSS outage drift (mean ± std over runs)")
    return fig


def histogram_figure(results: list[dict]):
    """Distribution of the horizontal error samples (~1 Hz) of every run, per class, one
    panel per scheme."""
    groups = _by(results, "scheme", "imu")
    if not groups:
        return None
    schemes = sorted({k[0] for k in groups})
    imus = _order(k[1] for k in groups)
    fig, axs = plt.subplots(1, len(schemes), figsize=(max(8, 6 * len(schemes)), 4), squeeze=False,
                            constrained_layout=True)
    for ax, scheme in zip(axs[0], schemes):
        for i, imu in enumerate(imus):
            rs = groups.get((scheme, imu))
            if not rs:
                continue
            h = np.maximum(np.concatenate([r["curve"].h_m.to_numpy() for r in rs]), 1e-4)
            bins = np.logspace(np.log10(h.min()), np.log10(h.max() * 1.0001 + 1e-9), 40)
            ax.hist(h, bins=bins, histtype="step", lw=1.3, color=f"C{i % 10}", label=imu)
        ax.set_xscale("log")
        ax.set_xlabel("horizontal error [m]")
        ax.set_ylabel("samples")
        ax.set_title(scheme)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("horizontal error histograms (all runs, ~1 Hz samples)")
    return fig


def track_figure(results: list[dict], profile: str, aircraft: str):
    """Ground track: truth and, per class, the first run's estimate; one panel per scheme."""
    sel = [r for r in results if (r["record"]["key"]["profile"], r["record"]["key"]["aircraft"])
           == (profile, aircraft)]
    groups = _by(sel, "scheme", "imu")
    if not groups:
        return None
    schemes = sorted({k[0] for k in groups})
    imus = _order(k[1] for k in groups)
    fig, axs = plt.subplots(1, len(schemes), figsize=(max(7, 5.5 * len(schemes)), 5.5),
                            squeeze=False, constrained_layout=True)
    for ax, scheme in zip(axs[0], schemes):
        first = None
        for i, imu in enumerate(imus):
            rs = sorted(groups.get((scheme, imu), []), key=lambda r: r["record"]["run_id"])
            if not rs:
                continue
            c = rs[0]["curve"]
            if first is None:
                first = c
                lat0, lon0 = c.truth_lat_rad.iloc[0], c.truth_lon_rad.iloc[0]
                en = _en(c.truth_lat_rad, c.truth_lon_rad, lat0, lon0)
                ax.plot(en[0], en[1], "k-", lw=2.2, label="truth")
            en = _en(c.lat_rad, c.lon_rad, lat0, lon0)
            ax.plot(en[0], en[1], "--", color=f"C{i % 10}", lw=1.1, label=imu)
        tx, ty = _en(first.truth_lat_rad, first.truth_lon_rad, lat0, lon0)
        pad = max(0.5, 0.15 * max(np.ptp(tx), np.ptp(ty)))
        ax.set_xlim(tx.min() - pad, tx.max() + pad)
        ax.set_ylim(ty.min() - pad, ty.max() + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("east [km]")
        ax.set_ylabel("north [km]")
        ax.set_title(scheme)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"ground tracks: {profile} on {aircraft} (first seed of each class)")
    return fig


def _en(lat, lon, lat0, lon0):
    lat, lon = np.asarray(lat), np.asarray(lon)
    return ((lon - lon0) * 6378137.0 * np.cos(lat0) / 1000.0, (lat - lat0) * 6378137.0 / 1000.0)


def trend_figure(trends: dict):
    """Each headline metric over the last nights, one line per group."""
    mets = [m for m, rows in trends.items() if len({r["campaign_id"] for r in rows}) > 1]
    if not mets:
        return None
    fig, axs = plt.subplots(len(mets), 1, figsize=(11, 2.8 * len(mets)), squeeze=False,
                            constrained_layout=True)
    for ax, m in zip(axs[:, 0], mets):
        by: dict = {}
        for r in trends[m]:
            by.setdefault(r["group"], []).append(r)
        for i, (grp, rs) in enumerate(sorted(by.items())):
            ax.plot([r["campaign_id"] for r in rs], [r["mean"] for r in rs], "o-", ms=3, lw=1,
                    color=f"C{i % 10}", label=grp)
        vals = [r["mean"] for r in trends[m] if r["mean"] is not None]
        if vals and min(vals) > 0 and max(vals) / min(vals) > 20:
            ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(_title(m), fontsize=8)
        ax.set_xlabel("campaign id")
        ax.grid(alpha=0.3)
        if len(by) <= 12:
            ax.legend(fontsize=6, ncol=2)
    fig.suptitle("trends over the last nights (Monte Carlo mean per group)")
    return fig


def figures(report: dict, results: list[dict]) -> list[tuple[str, str]]:
    """(caption, base64 PNG) of every figure of the report."""
    out = []
    pairs = sorted({(r["record"]["key"]["profile"], r["record"]["key"]["aircraft"])
                    for r in results})
    for p, a in pairs:
        out.append((f"Error growth, {p} on {a}", _png(growth_figure(results, p, a))))
    for cap, fig in (("GNSS outage drift", outage_figure(report["groups"])),
                     ("Error histograms", histogram_figure(results))):
        if fig is not None:
            out.append((cap, _png(fig)))
    for p, a in pairs:
        fig = track_figure(results, p, a)
        if fig is not None:
            out.append((f"Ground tracks, {p} on {a}", _png(fig)))
    fig = trend_figure(report.get("trends", {}))
    if fig is not None:
        out.append(("Trends", _png(fig)))
    return out


# ------------------------------------------------------------------------ markdown
def markdown(report: dict) -> str:
    meta, e = report["meta"], md_escape
    lines = [f"# Nightly accuracy report: {e(meta['name'])} ({e(meta['date'])})", ""]
    if meta.get("description"):
        lines += [e(meta["description"]), ""]
    if meta.get("notes"):
        lines += [f"Notes: {e(meta['notes'])}", ""]
    c = meta["counts"]
    lines += [f"Campaign {meta.get('campaign_id')}: {c['ok']} ok, {c['failed']} failed, "
              f"{c['skipped']} resumed of {c['runs']} runs; {_wall(meta)} on "
              f"{e(meta['executor'])}; commit {e(meta['git_commit'])}.", "",
              "Monte Carlo mean ± standard deviation over the seeds of each group.", ""]
    reg = report["regressions"]
    lines += ([f"**{len(reg)} regression(s) beyond threshold:**", ""]
              + [f"- {e(r['group'])} {e(r['metric'])} vs {r['against']}: {_num(r['value'])} "
                 f"(was {_num(r['reference'])}, limit {_num(r['limit'])}) {e(r['note'])}"
                 for r in reg] + [""] if reg else ["No regression beyond threshold.", ""])
    for title, rows in _tables(report["groups"]):
        cols = _columns(rows)
        lines += [f"## {e(title)}", "",
                  "| scheme | class | runs ok/failed | "
                  + " | ".join(_title(m) for m in cols) + " |",
                  "|---|---|---|" + "---|" * len(cols)]
        for g in rows:
            lines.append(f"| {e(g['scheme'])} | {e(g['imu'])} | {g['n_ok']}/{g['n_failed']} | "
                         + " | ".join(fmt_stat(g["metrics"].get(m), m) for m in cols) + " |")
        lines.append("")
    for name, comp in report["comparisons"].items():
        if comp.get("rows"):
            camp = comp.get("campaign") or {}
            lines += [f"## Against the {name} ({e(camp.get('label', ''))})", "",
                      "| group | metric | now | then | change | limit | regressed |",
                      "|---|---|---|---|---|---|---|"]
            for r in comp["rows"]:
                flag = "**YES**" if r["regressed"] else ""
                lines.append(f"| {e(r['group'])} | {e(r['metric'])} | {_num(r['value'])} | "
                             f"{_num(r['reference'])} | {_num(r['change'])} | {_num(r['limit'])} "
                             f"| {flag} {e(r['note'])} |")
            lines.append("")
    lines += _trend_md(report.get("trends", {}))
    if report["failed"]:
        lines += ["## Failed runs", ""] + [f"- {e(f['run_id'])}: {e(f['reason'])}"
                                           for f in report["failed"]] + [""]
    return "\n".join(lines) + "\n"


def _trend_rows(rows: list[dict]) -> list[tuple[str, list]]:
    ids = sorted({r["campaign_id"] for r in rows})
    by: dict = {}
    for r in rows:
        by.setdefault(r["group"], {})[r["campaign_id"]] = r["mean"]
    return [(g, [v.get(i) for i in ids]) for g, v in sorted(by.items())]


def _trend_md(trends: dict) -> list[str]:
    out = []
    for m, rows in trends.items():
        if not rows:
            continue
        out += [f"## Trend: {md_escape(m)}", "", "| group | nights | trend | previous | latest |",
                "|---|---|---|---|---|"]
        for g, vals in _trend_rows(rows):
            have = [v for v in vals if v is not None]
            prev = _num(have[-2]) if len(have) > 1 else ""
            out.append(f"| {md_escape(g)} | {len(have)} | {sparkline(vals)} | {prev} | "
                       f"{_num(have[-1]) if have else ''} |")
        out.append("")
    return out


# ---------------------------------------------------------------------------- html
def html_page(report: dict, figs: list[tuple[str, str]]) -> str:
    """index.html from templates/nightly.html.j2 (autoescaped): the numbers are formatted
    here, the markup lives in the template."""
    from analysis.templating import render

    meta, reg = report["meta"], report["regressions"]
    bad = {r["group"] for r in reg}
    tables = []
    for title, rows in _tables(report["groups"]):
        cols = _columns(rows)
        tables.append({"title": title, "heads": [_title(m) for m in cols], "rows": [
            {"scheme": g["scheme"], "imu": g["imu"], "n_ok": g["n_ok"], "n_failed": g["n_failed"],
             "regressed": "/".join(str(g[f]) for f in ("profile", "aircraft", "outage", "scheme",
                                                        "imu")) in bad,
             "cells": [fmt_stat(g["metrics"].get(m), m) for m in cols]} for g in rows]})
    return render("nightly.html.j2", meta=meta, counts=meta["counts"], wall=_wall(meta),
                  css=_CSS, regressions=[_row_text(r) for r in reg], tables=tables,
                  comparisons=_comparisons(report["comparisons"]), figures=figs,
                  trends=_trends(report.get("trends", {})), failed=report["failed"],
                  packages="\n".join(f"{k} {v}" for k, v in meta.get("packages", {}).items()))


def _row_text(r: dict) -> dict:
    """A regression row with its numbers formatted for the page."""
    return {**r, **{k: _num(r[k]) for k in ("value", "reference", "change", "limit")}}


def _comparisons(comparisons: dict) -> list[dict]:
    out = []
    for name, comp in comparisons.items():
        camp = comp.get("campaign")
        out.append({"name": name, "label": None if camp is None else camp.get("label", ""),
                    "rows": [_row_text(r) for r in comp["rows"]] if camp else []})
    return out


def _trends(trends: dict) -> list[dict]:
    out = []
    for m, rows in trends.items():
        if not rows:
            continue
        items = []
        for g, vals in _trend_rows(rows):
            have = [v for v in vals if v is not None]
            items.append({"group": g, "nights": len(have), "spark": sparkline(vals),
                          "previous": _num(have[-2]) if len(have) > 1 else "",
                          "latest": _num(have[-1]) if have else ""})
        out.append({"title": _title(m), "metric": m,
                    "nights": len({r["campaign_id"] for r in rows}), "rows": items})
    return out


def write_report(out_dir: str | Path, report: dict, results: list[dict]) -> dict[str, Path]:
    """Write index.html, summary.md and summary.json (atomically) into ``out_dir``."""
    from harness.io import write_json, write_text

    out = Path(out_dir)
    figs = figures(report, results)
    return {"html": write_text(html_page(report, figs), out / "index.html"),
            "md": write_text(markdown(report), out / "summary.md"),
            "json": write_json(report, out / "summary.json")}
