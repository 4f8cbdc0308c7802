"""The results history: an SQLite database of campaigns, flights, runs and their metrics.

Default ``runs/history.sqlite`` (``--db PATH``). Every write is one transaction, so a kill
leaves the database at the last complete write. The schema version is SQLite's
``user_version``; a database written by a newer harness is refused, an older one migrated.

Tables (schema version 1):
    campaigns  one row per campaign (name, matrix fingerprint and folder, status, timings,
               git commit, package versions, matrix summary); the same folder and
               fingerprint run again (resume) is the same campaign
    flights    one row per (campaign, truth): key, status, reason, timings
    runs       one row per (campaign, run): key (profile, aircraft, env seed, IMU class,
               scheme, seed, outage scenario), status, reason, config, metrics, timings
    metrics    one row per (run, flattened metric name): numeric value or NULL
    baselines  pinned baseline campaign per campaign name
"""
from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

SCHEMA_VERSION = 1
DEFAULT_DB = Path("runs/history.sqlite")

_SCHEMA_V1 = """
CREATE TABLE campaigns (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    fingerprint TEXT NOT NULL,
    work_dir TEXT NOT NULL,
    status TEXT NOT NULL,
    started_utc TEXT NOT NULL,
    finished_utc TEXT,
    wall_s REAL,
    n_runs INTEGER, n_ok INTEGER, n_failed INTEGER, n_skipped INTEGER,
    scheduler TEXT,
    git_commit TEXT NOT NULL,
    packages_json TEXT NOT NULL,
    matrix_json TEXT NOT NULL,
    UNIQUE (work_dir, fingerprint)
);
CREATE TABLE flights (
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    flight_id TEXT NOT NULL,
    profile TEXT NOT NULL, aircraft TEXT NOT NULL, env_seed INTEGER NOT NULL,
    status TEXT NOT NULL, reason TEXT, sim_s REAL, wall_s REAL,
    PRIMARY KEY (campaign_id, flight_id)
);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    run_id TEXT NOT NULL,
    flight_id TEXT NOT NULL,
    profile TEXT NOT NULL, aircraft TEXT NOT NULL, env_seed INTEGER NOT NULL,
    imu TEXT NOT NULL, scheme TEXT NOT NULL, seed INTEGER NOT NULL, outage TEXT NOT NULL,
    status TEXT NOT NULL, reason TEXT, stage TEXT,
    config_hash TEXT NOT NULL, config_json TEXT, metrics_json TEXT, timings_json TEXT,
    wall_s REAL, started_utc TEXT, finished_utc TEXT, host TEXT,
    UNIQUE (campaign_id, run_id)
);
CREATE TABLE metrics (
    run_pk INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (run_pk, name)
);
CREATE INDEX metrics_by_name ON metrics(name);
CREATE TABLE baselines (
    name TEXT PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id),
    pinned_utc TEXT NOT NULL
);
"""
_MIGRATIONS = {1: _SCHEMA_V1}  # version -> script from version - 1
_KEY = ("profile", "aircraft", "env_seed", "imu", "scheme", "seed", "outage")


class HistoryError(ValueError):
    """The history database cannot be used (not a database, locked, unreadable, a newer
    schema); the message names the file and what to do. `harness` exits with code 6."""


#: seconds a read-only call waits for a writer's lock before giving up
READ_TIMEOUT_S = 5.0


class History:
    """A connection to the history database (use as a context manager or call close()).

    ``read_only`` opens an existing database without ever creating, migrating or writing
    it (a missing or 0-byte file is an error, not a new database)."""

    def __init__(self, path: str | Path = DEFAULT_DB, read_only: bool = False):
        self.path = Path(path)
        self.read_only = read_only
        self._check_file()
        try:
            if read_only:
                self.db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True,
                                          timeout=READ_TIMEOUT_S)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.db = sqlite3.connect(self.path, timeout=30.0)
            self.db.row_factory = sqlite3.Row
            self.db.execute("PRAGMA foreign_keys = ON")
            self._migrate()
        except sqlite3.Error as exc:
            raise HistoryError(describe_db_error(self.path, exc)) from None

    def _check_file(self) -> None:
        p = self.path
        if p.is_dir():
            raise HistoryError(f"--db {p}: is a directory, not a history database; give the "
                               "path of a .sqlite file")
        if self.read_only and not p.is_file():
            raise HistoryError(f"--db {p}: no history database there yet (a campaign or "
                               "`harness nightly` creates it)")
        if self.read_only and p.stat().st_size == 0:
            raise HistoryError(f"--db {p}: the file is empty (0 bytes), not a history database; "
                               "a campaign or `harness nightly` with this --db starts a new one")

    def __enter__(self) -> "History":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.db.close()

    @property
    def version(self) -> int:
        return self.db.execute("PRAGMA user_version").fetchone()[0]

    def _migrate(self) -> None:
        v = self.version
        if v > SCHEMA_VERSION:
            raise HistoryError(f"{self.path}: history schema version {v} is newer than this "
                               f"harness supports ({SCHEMA_VERSION}); upgrade the harness or "
                               "use another --db")
        if v == 0 and self.db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
            raise HistoryError(f"--db {self.path}: an SQLite database, but not a harness "
                               "history (it has other tables); give another --db")
        if self.read_only:
            if v < SCHEMA_VERSION:
                raise HistoryError(f"--db {self.path}: history schema version {v} is older "
                                   f"than this harness ({SCHEMA_VERSION}); any campaign run "
                                   "with this --db migrates it")
            return
        for target in range(v + 1, SCHEMA_VERSION + 1):
            with self.db:
                self.db.executescript("BEGIN;" + _MIGRATIONS[target]
                                      + f"PRAGMA user_version = {target};COMMIT;")

    # ------------------------------------------------------------------ writes
    def start_campaign(self, name: str, fingerprint: str, work_dir: str, matrix: dict,
                       git_commit: str, packages: dict, scheduler: str, started_utc: str,
                       n_runs: int) -> int:
        """The campaign's id: the existing one for the same folder and matrix (resume),
        else a new row."""
        with self.db:
            row = self.db.execute("SELECT id FROM campaigns WHERE work_dir = ? AND "
                                  "fingerprint = ?", (work_dir, fingerprint)).fetchone()
            if row is not None:
                self.db.execute("UPDATE campaigns SET status = 'running', scheduler = ?, "
                                "git_commit = ?, packages_json = ? WHERE id = ?",
                                (scheduler, git_commit, json.dumps(packages), row["id"]))
                return int(row["id"])
            cur = self.db.execute(
                "INSERT INTO campaigns (name, fingerprint, work_dir, status, started_utc, "
                "n_runs, scheduler, git_commit, packages_json, matrix_json) "
                "VALUES (?, ?, ?, 'running', ?, ?, ?, ?, ?, ?)",
                (name, fingerprint, work_dir, started_utc, n_runs, scheduler, git_commit,
                 json.dumps(packages), json.dumps(matrix)))
            return int(cur.lastrowid)

    def finish_campaign(self, campaign_id: int, status: str, finished_utc: str, wall_s: float,
                        n_ok: int, n_failed: int, n_skipped: int) -> None:
        with self.db:
            self.db.execute("UPDATE campaigns SET status = ?, finished_utc = ?, wall_s = ?, "
                            "n_ok = ?, n_failed = ?, n_skipped = ? WHERE id = ?",
                            (status, finished_utc, wall_s, n_ok, n_failed, n_skipped,
                             campaign_id))

    def record_flight(self, campaign_id: int, outcome) -> None:
        k = outcome.key
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO flights VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                            (campaign_id, outcome.flight_id, k["profile"], k["aircraft"],
                             k["env_seed"], outcome.status, outcome.reason, outcome.sim_s,
                             outcome.wall_s))

    def record_run(self, campaign_id: int, record: dict, config: dict | None = None) -> None:
        """Insert or replace one run and its flattened metrics, in one transaction."""
        from harness.campaign.summary import flat_metrics

        k = record["key"]
        with self.db:
            self.db.execute("DELETE FROM runs WHERE campaign_id = ? AND run_id = ?",
                            (campaign_id, record["run_id"]))
            cur = self.db.execute(
                "INSERT INTO runs (campaign_id, run_id, flight_id, profile, aircraft, env_seed,"
                " imu, scheme, seed, outage, status, reason, stage, config_hash, config_json, "
                "metrics_json, timings_json, wall_s, started_utc, finished_utc, host) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (campaign_id, record["run_id"], record["flight_id"], *(k[f] for f in _KEY),
                 record["status"], record.get("reason"), record.get("stage"),
                 record["config_hash"], json.dumps(config, default=str) if config else None,
                 json.dumps(record.get("metrics")), json.dumps(record.get("timings")),
                 (record.get("timings") or {}).get("total_s"), record.get("started_utc"),
                 record.get("finished_utc"), record.get("host")))
            if record["status"] == "ok" and record.get("metrics"):
                rows = [(cur.lastrowid, n, v if v is None or math.isfinite(v) else None)
                        for n, v in flat_metrics(record["metrics"]).items()]
                self.db.executemany("INSERT INTO metrics VALUES (?, ?, ?)", rows)

    def pin_baseline(self, campaign_id: int, pinned_utc: str) -> str:
        row = self.campaign(campaign_id)
        if row is None:
            raise ValueError(f"{self.path}: no campaign with id {campaign_id}; `harness "
                             "history` (without a metric) lists the campaigns")
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO baselines VALUES (?, ?, ?)",
                            (row["name"], campaign_id, pinned_utc))
        return row["name"]

    # ------------------------------------------------------------------- reads
    def campaign(self, campaign_id: int) -> dict | None:
        row = self.db.execute("SELECT * FROM campaigns WHERE id = ?", (campaign_id,)).fetchone()
        return dict(row) if row else None

    def campaigns(self, name: str | None = None, last: int | None = None) -> list[dict]:
        """Campaigns oldest first (the last ``last`` of them), optionally of one name."""
        q, args = "SELECT * FROM campaigns", []
        if name:
            q, args = q + " WHERE name = ?", [name]
        q += " ORDER BY id DESC"
        if last:
            q, args = q + " LIMIT ?", args + [int(last)]
        return [dict(r) for r in self.db.execute(q, args).fetchall()][::-1]

    def previous_campaign(self, name: str, before_id: int) -> dict | None:
        row = self.db.execute("SELECT * FROM campaigns WHERE name = ? AND id < ? AND status = "
                              "'complete' ORDER BY id DESC LIMIT 1", (name, before_id)).fetchone()
        return dict(row) if row else None

    def baseline(self, name: str) -> dict | None:
        row = self.db.execute("SELECT campaign_id FROM baselines WHERE name = ?",
                              (name,)).fetchone()
        return self.campaign(row[0]) if row else None

    def run_records(self, campaign_id: int) -> list[dict]:
        """The campaign's runs as records (key, status, reason, metrics), in run-id order."""
        rows = self.db.execute("SELECT * FROM runs WHERE campaign_id = ? ORDER BY run_id",
                               (campaign_id,)).fetchall()
        return [{"run_id": r["run_id"], "key": {f: r[f] for f in _KEY}, "status": r["status"],
                 "reason": r["reason"], "metrics": json.loads(r["metrics_json"] or "null")}
                for r in rows]

    def trend(self, metric: str, name: str | None = None, last: int = 30) -> list[dict]:
        """Per campaign (the last ``last``, oldest first) and group: mean, min, max and count
        of ``metric`` over the group's successful runs."""
        camps = self.campaigns(name, last)
        if not camps:
            return []
        ids = [c["id"] for c in camps]
        marks = ",".join("?" * len(ids))
        rows = self.db.execute(
            "SELECT r.campaign_id, r.profile, r.aircraft, r.outage, r.scheme, r.imu, "
            "AVG(m.value) AS mean, MIN(m.value) AS min, MAX(m.value) AS max, "
            "COUNT(m.value) AS n FROM metrics m JOIN runs r ON m.run_pk = r.id "
            f"WHERE m.name = ? AND r.status = 'ok' AND r.campaign_id IN ({marks}) "
            "GROUP BY r.campaign_id, r.profile, r.aircraft, r.outage, r.scheme, r.imu "
            "ORDER BY r.campaign_id", [metric, *ids]).fetchall()
        by_id = {c["id"]: c for c in camps}
        out = []
        for r in rows:
            if not r["n"]:
                continue  # only nulls (e.g. never reached 100 m)
            c = by_id[r["campaign_id"]]
            out.append({"campaign_id": r["campaign_id"], "started_utc": c["started_utc"],
                        "git_commit": c["git_commit"], "name": c["name"],
                        "group": "/".join(str(r[f]) for f in
                                          ("profile", "aircraft", "outage", "scheme", "imu")),
                        "mean": r["mean"], "min": r["min"], "max": r["max"], "n": r["n"]})
        return out

    def metric_names(self) -> list[str]:
        return [r[0] for r in self.db.execute("SELECT DISTINCT name FROM metrics ORDER BY name")]


def describe_db_error(path: Path, exc: sqlite3.Error) -> str:
    """One line for an SQLite error on the history file ``path``."""
    text = str(exc)
    if isinstance(exc, sqlite3.DatabaseError) and "not a database" in text:
        return (f"--db {path}: not an SQLite history database (corrupt or another kind of "
                "file); move it away or give another --db")
    if "locked" in text or "busy" in text:
        return (f"--db {path}: the database is locked by another process (a campaign or "
                "nightly still writing?); try again when it has finished")
    if "readonly" in text or "read-only" in text:
        return f"--db {path}: the database is read-only ({text}); give a writable --db"
    if "unable to open" in text:
        return f"--db {path}: cannot open the database ({text}); check the path and permissions"
    return f"--db {path}: history database error: {text}"
