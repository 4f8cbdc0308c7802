"""`harness campaign|nightly|history|bench`: registered into the main parser by harness.cli."""
from __future__ import annotations

import signal
import sys
from pathlib import Path

from harness.run_limits import DEFAULT_TIMEOUT_S
from harness.cliargs import AT_LEAST_ONE, number
from harness.config import PROFILE_DIR

DEFAULT_MATRIX = PROFILE_DIR / "nightly.toml"
DEFAULT_DB = "runs/history.sqlite"


def register(sub) -> None:
    """Add the campaign sub-commands to the harness argument parser."""
    c = sub.add_parser("campaign", help="run a campaign matrix on the local cores or a Dask "
                       "cluster (resumes an interrupted one)")
    c.add_argument("matrix", help="campaign matrix TOML (see trajectories/nightly.toml)")
    c.add_argument("--out", help="campaign folder (default runs/campaign-NAME)")
    _common(c)
    c.set_defaults(func=cmd_campaign)
    n = sub.add_parser("nightly", help="run the nightly campaign and write the accuracy report; "
                       "exit 1 when a metric regresses beyond its threshold")
    n.add_argument("matrix", nargs="?", default=str(DEFAULT_MATRIX),
                   help="campaign matrix TOML (default trajectories/nightly.toml)")
    n.add_argument("--out", help="report folder (default reports/YYYY-MM-DD, UTC)")
    n.add_argument("--baseline", help="summary.json of a pinned baseline night (default: the "
                   "matrix's [report] baseline, else the campaign pinned in the history)")
    _common(n)
    n.set_defaults(func=cmd_nightly)
    h = sub.add_parser("history", help="trend of a metric over the last campaigns, list or "
                       "pin campaigns")
    h.add_argument("metric", nargs="?", help="dotted metric name, e.g. position.rms_h_m or "
                   "drift.time_to_100m_s (without it: list the campaigns)")
    h.add_argument("--last", type=number(int, AT_LEAST_ONE), default=30,
                   help="number of campaigns (default 30)")
    h.add_argument("--db", default=DEFAULT_DB, help=f"history database (default {DEFAULT_DB})")
    h.add_argument("--name", help="only campaigns of this matrix name")
    h.add_argument("--group", help="only groups containing this text (e.g. free/tactical)")
    h.add_argument("--pin", type=int, metavar="CAMPAIGN_ID",
                   help="pin this campaign as the baseline of its matrix name")
    h.add_argument("--metrics", action="store_true", help="list the recorded metric names")
    h.set_defaults(func=cmd_history)
    b = sub.add_parser("bench", help="time every pipeline stage (one JSON line per stage)")
    b.add_argument("--quick", action="store_true", help="short simulations (smoke test)")
    b.add_argument("--stage", action="append", help="only this stage (repeatable)")
    b.add_argument("--repeat", type=number(int, AT_LEAST_ONE),
                   help="timed repetitions per stage (default 3; quick 1)")
    b.set_defaults(func=cmd_bench)


def _common(p) -> None:
    p.add_argument("--db", default=DEFAULT_DB, help=f"history database (default {DEFAULT_DB})")
    p.add_argument("--no-history", action="store_true", help="do not record in the database")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of local processes")
    p.add_argument("--workers", type=number(int, AT_LEAST_ONE),
                   help="local worker processes (default: all cores)")
    p.add_argument("--run-timeout-s", type=number(float), default=DEFAULT_TIMEOUT_S,
                   help="local pool: wall-clock limit of each run and flight; an overdue "
                   f"worker is killed and its run recorded as failed (default "
                   f"{DEFAULT_TIMEOUT_S:g} s)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run failed runs again when resuming (finished ok runs are kept)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _sigterm_as_interrupt() -> None:
    """`kill` (SIGTERM) stops a campaign the way Ctrl-C does: finished runs are kept and
    the campaign is marked interrupted."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")
    signal.signal(signal.SIGTERM, handler)


def _history(args):
    from harness.history import History

    return None if getattr(args, "no_history", False) else History(args.db)


def _interruptible(args, what: str, kept_in: Path, run):
    """``run(history)`` with SIGTERM treated as Ctrl-C; on an interruption say where the
    finished runs are and return None (exit 130). The history is always closed."""
    _sigterm_as_interrupt()
    h = _history(args)
    try:
        return run(h)
    except KeyboardInterrupt:
        print(f"harness {what}: interrupted; the finished runs are kept in {kept_in}; run the "
              "same command again to resume", file=sys.stderr)
        return None
    finally:
        if h is not None:
            h.close()


def cmd_campaign(args) -> int:
    from harness.campaign import load_matrix, run_campaign
    from harness.campaign.summary import summarize

    matrix = load_matrix(args.matrix)
    out = Path(args.out or f"runs/campaign-{matrix.name}")
    o = _interruptible(args, "campaign", out, lambda h: run_campaign(
        matrix, out, history=h, scheduler=args.scheduler, workers=args.workers,
        progress=not args.quiet, retry_failed=args.retry_failed, timeout_s=args.run_timeout_s))
    if o is None:
        return 130
    _print_summary(summarize(o.records))
    print(f"campaign {matrix.name}: {o.n_ok} ok, {o.n_failed} failed, {o.n_skipped} resumed "
          f"of {o.n_runs} runs in {o.wall_s:.1f} s on {o.executor} -> {out}")
    for r in o.records:
        if r["status"] != "ok":
            print(f"  failed {r['run_id']}: {r['reason']}", file=sys.stderr)
    return 1 if o.n_runs and o.n_failed == o.n_runs else 0


def _print_summary(groups: dict) -> None:
    from analysis.nightly_report import fmt_stat

    for label, g in groups.items():
        s = g["metrics"].get("position.rms_h_m")
        print(f"{label:60s} ok {g['n_ok']:3d} failed {g['n_failed']:3d}  "
              f"RMS h [m] {fmt_stat(s)}")


def cmd_nightly(args) -> int:
    from harness.campaign import load_matrix
    from harness.campaign.nightly import run_nightly, today

    matrix = load_matrix(args.matrix)
    out = Path(args.out or f"reports/{today()}")
    res = _interruptible(args, "nightly", out / "campaign", lambda h: run_nightly(
        matrix, out, h, scheduler=args.scheduler, workers=args.workers,
        baseline=args.baseline, progress=not args.quiet, retry_failed=args.retry_failed,
        timeout_s=args.run_timeout_s))
    if res is None:
        return 130
    o = res.outcome
    print(f"nightly {matrix.name}: {o.n_ok} ok, {o.n_failed} failed, {o.n_skipped} resumed of "
          f"{o.n_runs} runs in {o.wall_s:.1f} s")
    print(f"report: {res.paths['html']}")
    for r in res.regressed:
        print(f"REGRESSION {r['group']} {r['metric']} vs {r['against']}: {r['value']} (was "
              f"{r['reference']}, limit {r['limit']}) {r['note']}", file=sys.stderr)
    return 1 if res.regressed else 0


def cmd_history(args) -> int:
    from harness.campaign.work import utc_now
    from harness.history import History

    if args.pin is not None and not Path(args.db).is_file():
        raise ValueError(f"--db {args.db}: no history database there yet (a campaign or "
                         "`harness nightly` creates it)")
    with History(args.db, read_only=args.pin is None) as h:
        if args.pin is not None:
            name = h.pin_baseline(args.pin, utc_now())
            print(f"campaign {args.pin} is now the pinned baseline of {name!r}")
            return 0
        if args.metrics:
            print("\n".join(h.metric_names()))
            return 0
        if not args.metric:
            return _list_campaigns(h, args)
        rows = h.trend(args.metric, args.name, args.last)
        if args.group:
            rows = [r for r in rows if args.group in r["group"]]
        if not rows:
            raise ValueError(f"no values of metric {args.metric!r} in {args.db}"
                             + (f" for name {args.name!r}" if args.name else "")
                             + "; `harness history --metrics` lists the recorded names")
        print(format_trend(args.metric, rows))
    return 0


def _list_campaigns(h, args) -> int:
    camps = h.campaigns(args.name, args.last)
    print(f"{'id':>4s}  {'name':16s} {'started (UTC)':25s} {'status':11s} {'ok':>5s} "
          f"{'failed':>6s} {'wall s':>8s}  commit")
    for c in camps:
        print(f"{c['id']:4d}  {c['name']:16s} {c['started_utc']:25s} {c['status']:11s} "
              f"{c['n_ok'] or 0:5d} {c['n_failed'] or 0:6d} {c['wall_s'] or 0:8.1f}  "
              f"{c['git_commit'][:12]}")
    return 0


def format_trend(metric: str, rows: list[dict]) -> str:
    """A trend table: one line per group with the Monte Carlo mean of each campaign."""
    from analysis.nightly_report import _trend_rows, sparkline

    ids = sorted({r["campaign_id"] for r in rows})
    when = {r["campaign_id"]: (r["started_utc"][:10], r["git_commit"][:8]) for r in rows}
    lines = [f"{metric}: Monte Carlo mean per group over {len(ids)} campaign(s) "
             f"(ids {ids[0]}..{ids[-1]}, oldest first)"]
    width = max(len(g) for g, _ in _trend_rows(rows))
    lines.append(f"{'group':{width}s}  {'trend':{min(len(ids), 30)}s}  {'first':>10s} "
                 f"{'previous':>10s} {'latest':>10s} {'change':>8s}")
    for g, vals in _trend_rows(rows):
        have = [v for v in vals if v is not None]
        first, last = have[0], have[-1]
        prev = have[-2] if len(have) > 1 else None
        change = f"{(last - prev) / abs(prev) * 100:+.1f}%" if prev else ""
        lines.append(f"{g:{width}s}  {sparkline(vals):{min(len(ids), 30)}s}  {first:10.4g} "
                     + (f"{prev:10.4g}" if prev is not None else f"{'':10s}")
                     + f" {last:10.4g} {change:>8s}")
    lines.append("campaigns: " + ", ".join(f"{i} ({when[i][0]}, {when[i][1]})" for i in ids))
    return "\n".join(lines)


def cmd_bench(args) -> int:
    from harness.bench import run_bench

    return run_bench(quick=args.quick, stages=args.stage, repeat=args.repeat)
