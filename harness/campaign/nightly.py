"""`harness nightly`: run (or resume) the campaign, compare it with the previous night and the
pinned baseline, write the report; regressions beyond threshold give exit code 1."""
from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from harness.campaign import store
from harness.campaign.executors import DEFAULT_TIMEOUT_S
from harness.campaign.matrix import Matrix
from harness.campaign.runner import CampaignOutcome, run_campaign
from harness.campaign.summary import HEADLINE, regressions, summarize


@dataclass(frozen=True)
class NightlyResult:
    outcome: CampaignOutcome
    report: dict
    paths: dict
    regressed: list[dict]


def today() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d")


def run_nightly(matrix: Matrix, out_dir: str | Path, history, scheduler: str | None = None,
                workers: int | None = None, baseline: str | None = None,
                progress: bool = True, retry_failed: bool = False,
                timeout_s: float | None = DEFAULT_TIMEOUT_S) -> NightlyResult:
    """Campaign in ``out_dir/campaign``; report files in ``out_dir``."""
    from analysis.nightly_report import write_report

    out = Path(out_dir)
    outcome = run_campaign(matrix, out / "campaign", history=history, scheduler=scheduler,
                           workers=workers, progress=progress, retry_failed=retry_failed,
                           timeout_s=timeout_s)
    results = store.load_results(out / "campaign", [r.run_id for r in matrix.runs])
    report = build_report(matrix, outcome, [r["record"] for r in results], history, baseline)
    paths = write_report(out, report, results)
    return NightlyResult(outcome, report, paths, report["regressions"])


def build_report(matrix: Matrix, outcome: CampaignOutcome, records: list[dict], history,
                 baseline: str | None = None) -> dict:
    extra = [t.metric for t in matrix.thresholds if t.metric != "failed_runs"]
    groups = summarize(records, extra)
    camp = history.campaign(outcome.campaign_id) if history is not None else None
    comparisons = {}
    prev = history.previous_campaign(matrix.name, outcome.campaign_id) if history else None
    comparisons["previous night"] = _compare(groups, matrix, prev, history, "previous night")
    comparisons["pinned baseline"] = _baseline(groups, matrix, history, baseline, outcome)
    trends = {}
    if history is not None:
        for m in list(HEADLINE) + extra:
            trends[m] = history.trend(m, matrix.name, matrix.trend_nights)
    failed = [{"run_id": r["run_id"], "key": r["key"], "reason": r.get("reason")}
              for r in records if r["status"] != "ok"]
    meta = {**matrix.to_dict(), "date": today(), "campaign_id": outcome.campaign_id,
            "counts": {"runs": outcome.n_runs, "ok": outcome.n_ok, "failed": outcome.n_failed,
                       "skipped": outcome.n_skipped},
            "wall_s": outcome.wall_s, "total_wall_s": outcome.total_wall_s,
            "executor": outcome.executor, "status": outcome.status,
            "git_commit": camp["git_commit"] if camp else "unknown",
            "packages": json.loads(camp["packages_json"]) if camp else {}}
    regressed = [r for comp in comparisons.values() for r in comp["rows"] if r["regressed"]]
    return {"meta": meta, "groups": groups, "comparisons": comparisons,
            "regressions": regressed, "trends": trends, "failed": failed}


def _label(c: dict) -> str:
    return f"campaign {c['id']}, {c['started_utc']}, commit {c['git_commit'][:10]}"


def _compare(groups: dict, matrix: Matrix, camp: dict | None, history, against: str) -> dict:
    if camp is None:
        return {"campaign": None, "rows": []}
    extra = [t.metric for t in matrix.thresholds if t.metric != "failed_runs"]
    ref = summarize(history.run_records(camp["id"]), extra)
    return {"campaign": {"id": camp["id"], "label": _label(camp)},
            "rows": regressions(groups, ref, matrix.thresholds, against)}


def _baseline(groups: dict, matrix: Matrix, history, path: str | None,
              outcome: CampaignOutcome) -> dict:
    """A summary.json given on the command line or in the matrix's [report] baseline, else
    the campaign pinned with `harness history --pin ID`."""
    path = path or matrix.baseline
    if path:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"baseline {p}: no such summary.json (give the summary.json of "
                             "a nightly report)")
        try:
            data = json.loads(p.read_text())
            ref = data["groups"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"baseline {p}: not a nightly summary.json ({exc})") from None
        return {"campaign": {"id": data.get("meta", {}).get("campaign_id"),
                             "label": f"{p} ({data.get('meta', {}).get('date', '?')})"},
                "rows": regressions(groups, ref, matrix.thresholds, "pinned baseline")}
    camp = history.baseline(matrix.name) if history is not None else None
    if camp is None or camp["id"] == outcome.campaign_id:
        return {"campaign": None, "rows": []}
    return _compare(groups, matrix, camp, history, "pinned baseline")
