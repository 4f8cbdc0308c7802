"""Run a campaign: fly each truth once, run every (class, scheme, seed, outage) on it, keep
every finished run on disk and in the history, resume where a previous attempt stopped."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from harness.campaign import store
from harness.campaign.executors import DEFAULT_TIMEOUT_S, make_executor
from harness.campaign.matrix import Matrix, RunSpec
from harness.campaign.provenance import git_commit, package_versions
from harness.campaign.work import FlightOutcome, utc_now
from harness.io import write_json


@dataclass
class CampaignOutcome:
    out_dir: Path
    campaign_id: int | None
    status: str  # "complete" | "interrupted"
    n_runs: int
    n_ok: int
    n_failed: int
    n_skipped: int
    wall_s: float
    executor: str
    records: list[dict] = field(default_factory=list)  # every run's result record
    total_wall_s: float = 0.0  # over every attempt (resumes) at this campaign


def _failed_record(spec: RunSpec, reason: str, stage: str) -> dict:
    now = utc_now()
    return {"record": {"run_id": spec.run_id, "flight_id": spec.flight_id, "key": spec.key(),
                       "status": "failed", "reason": reason, "stage": stage,
                       "config_hash": spec.config_hash, "metrics": None, "timings": {},
                       "started_utc": now, "finished_utc": now, "host": None, "pid": None},
            "curve": None, "log": f"{reason}\n"}


class _Campaign:
    """The bookkeeping of one attempt: files, history rows, counters, progress bar."""

    def __init__(self, matrix: Matrix, out: Path, history, executor, progress: bool,
                 on_result: Callable | None):
        from tqdm import tqdm

        self.m, self.out, self.h, self.ex = matrix, out, history, executor
        self.on_result = on_result
        self.t0 = time.perf_counter()
        self.started = utc_now()
        self.git, self.packages = git_commit(), package_versions()
        self.cid = None
        if history is not None:
            self.cid = history.start_campaign(
                matrix.name, matrix.fingerprint, str(out.resolve()), matrix.to_dict(), self.git,
                self.packages, executor.description, self.started, len(matrix.runs))
        self.n_ok = self.n_failed = self.n_skipped = 0
        self.records: dict[str, dict] = {}
        self.outcomes: dict = {}  # flight id -> FlightOutcome (to run a lost run again)
        self.attempts = self._previous_attempts()
        self.bar = tqdm(total=len(matrix.runs), unit="run", disable=not progress,
                        desc=f"campaign {matrix.name}", dynamic_ncols=True)

    def _previous_attempts(self) -> list[dict]:
        import json

        p = self.out / "campaign.json"
        try:
            old = json.loads(p.read_text()) if p.is_file() else {}
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("matrix", {}).get("fingerprint") != self.m.fingerprint:
            return []
        return list(old.get("attempts", []))

    def attempt(self, status: str) -> dict:
        return {"started_utc": self.started, "wall_s": time.perf_counter() - self.t0,
                "status": status, "executor": self.ex.description, "git_commit": self.git,
                "counts": self.counts()}

    def total_wall_s(self) -> float:
        return sum(a["wall_s"] for a in self.attempts) + time.perf_counter() - self.t0

    def write_status(self, status: str) -> None:
        write_json({"status": status, "campaign_id": self.cid,
                    "started_utc": (self.attempts or [self.attempt(status)])[0]["started_utc"],
                    "updated_utc": utc_now(), "wall_s": self.total_wall_s(),
                    "executor": self.ex.description, "git_commit": self.git,
                    "packages": self.packages, "counts": self.counts(),
                    "attempts": self.attempts + [self.attempt(status)],
                    "matrix": self.m.to_dict(), "runs": sorted(r.run_id for r in self.m.runs)},
                   self.out / "campaign.json")

    def counts(self) -> dict:
        return {"runs": len(self.m.runs), "ok": self.n_ok, "failed": self.n_failed,
                "skipped": self.n_skipped}

    def skipped(self, rec: dict, spec: RunSpec) -> None:
        self.n_skipped += 1
        self._count(rec)
        if self.h is not None:
            self.h.record_run(self.cid, rec, spec.config)

    def finished(self, result: dict, spec: RunSpec) -> None:
        store.write_run(self.out, result)
        rec = result["record"]
        self._count(rec)
        if self.h is not None:
            self.h.record_run(self.cid, rec, spec.config)
        if self.on_result is not None:
            self.on_result(rec)

    def _count(self, rec: dict) -> None:
        self.records[rec["run_id"]] = rec
        if rec["status"] == "ok":
            self.n_ok += 1
        else:
            self.n_failed += 1
        self.bar.set_postfix(ok=self.n_ok, failed=self.n_failed, skipped=self.n_skipped,
                             refresh=False)
        self.bar.update(1)

    def flight(self, outcome: FlightOutcome) -> None:
        store.write_flight(self.out, outcome)
        if self.h is not None:
            self.h.record_flight(self.cid, outcome)

    def close(self, status: str) -> CampaignOutcome:
        self.bar.close()
        wall = time.perf_counter() - self.t0
        if self.h is not None:
            self.h.finish_campaign(self.cid, status, utc_now(), self.total_wall_s(), self.n_ok,
                                   self.n_failed, self.n_skipped)
        self.write_status(status)
        recs = [self.records[k] for k in sorted(self.records)]
        return CampaignOutcome(self.out, self.cid, status, len(self.m.runs), self.n_ok,
                               self.n_failed, self.n_skipped, wall, self.ex.description, recs,
                               self.total_wall_s())


def run_campaign(matrix: Matrix, out_dir: str | Path, history=None, scheduler: str | None = None,
                 workers: int | None = None, progress: bool = True, retry_failed: bool = False,
                 on_result: Callable[[dict], None] | None = None,
                 timeout_s: float | None = DEFAULT_TIMEOUT_S) -> CampaignOutcome:
    """Run every run of ``matrix`` not already finished in ``out_dir``.

    ``history`` is an open :class:`harness.history.History` (or None). ``scheduler`` is a
    Dask scheduler address (else a local pool of ``workers`` processes). ``on_result`` is
    called with each new run record after it is saved. On KeyboardInterrupt the finished runs
    stay, the campaign is marked "interrupted" and the interrupt propagates. ``timeout_s``
    limits each run's (and flight's) wall time on the local pool: an overdue worker is killed
    and its run recorded as failed. A finished run whose files no longer read back (a corrupt
    curve.parquet or metrics.json) is done again; stray temporary files of an earlier,
    killed attempt are removed.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store.remove_stray_temporaries(out)
    ex = make_executor(scheduler, workers, timeout_s)
    try:
        c = _Campaign(matrix, out, history, ex, progress, on_result)
    except BaseException:
        ex.close(cancel=True)
        raise
    try:
        c.write_status("running")
        todo: dict[str, list[RunSpec]] = {}
        for spec in matrix.runs:
            rec = store.read_record(out, spec.run_id)
            if rec is not None and rec["status"] == "ok" and store.verify_run(out, rec):
                rec = None  # its outputs are damaged: run it again
            if rec is not None and rec.get("config_hash") == spec.config_hash and (
                    rec["status"] == "ok" or not retry_failed):
                c.skipped(rec, spec)
            else:
                todo.setdefault(spec.flight_id, []).append(spec)
        _execute(matrix, c, ex, todo)
    except BaseException as exc:
        ex.close(cancel=True)
        c.close("interrupted" if isinstance(exc, KeyboardInterrupt) else "aborted")
        raise
    ex.close()
    return c.close("complete")


def _execute(matrix: Matrix, c: _Campaign, ex, todo: dict[str, list[RunSpec]]) -> None:
    futures: dict = {}
    left: dict[str, int] = {fid: len(specs) for fid, specs in todo.items()}
    for fl in matrix.flights:
        if fl.flight_id not in todo:
            continue
        known = store.read_flight(c.out, fl.flight_id)
        tp = store.truth_path(c.out, fl.flight_id)
        if ex.truth_on_disk and known and known["status"] == "ok" and tp.is_file():
            outcome = FlightOutcome(**{**known, "truth_path": str(tp)})
            _submit_runs(c, ex, futures, todo, outcome, left)
        else:
            futures[ex.submit_flight(fl, str(tp))] = ("flight", fl)
    while futures:
        done, _ = ex.wait(list(futures), timeout=1.0)
        for fut in done:
            kind, spec = futures.pop(fut)
            exc = fut.exception()
            if exc is not None:  # the worker itself died (segfault, killed, timeout, lost)
                task = spec.flight_id if kind == "flight" else spec.run_id
                reason = ex.lost(exc, f"{kind}:{task}")
                if reason is None:  # an innocent task of a broken pool: run it again
                    futures[_resubmit(c, ex, kind, spec)] = (kind, spec)
                    continue
            if kind == "flight":
                outcome = fut.result() if exc is None else FlightOutcome(
                    spec.flight_id, spec.key(), "failed", reason, "worker", 0.0, 0.0)
                c.flight(outcome)
                _submit_runs(c, ex, futures, todo, outcome, left)
                continue
            result = fut.result() if exc is None else _failed_record(spec, reason, "worker")
            c.finished(result, spec)
            left[spec.flight_id] -= 1
            if left[spec.flight_id] == 0:
                ex.release(spec.flight_id)


def _resubmit(c: _Campaign, ex, kind: str, spec):
    if kind == "flight":
        return ex.submit_flight(spec, str(store.truth_path(c.out, spec.flight_id)))
    return ex.submit_run(spec, ex.truth_ref(spec.flight_id, c.outcomes[spec.flight_id]))


def _submit_runs(c: _Campaign, ex, futures: dict, todo: dict, outcome: FlightOutcome,
                 left: dict) -> None:
    specs = todo.get(outcome.flight_id, [])
    if outcome.status != "ok":
        for spec in specs:
            c.finished(_failed_record(spec, f"flight failed: {outcome.reason}",
                                      outcome.stage or "flight"), spec)
        ex.release(outcome.flight_id)
        return
    c.outcomes[outcome.flight_id] = outcome
    ref = ex.truth_ref(outcome.flight_id, outcome)
    for spec in specs:
        futures[ex.submit_run(spec, ref)] = ("run", spec)
