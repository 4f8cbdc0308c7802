"""What a stream plays: the run's DataFrames as time-indexed tables, read epoch by epoch.

A :class:`Timeline` holds the navigation solution, the truth, the emulated IMU and GNSS
fixes and, for filter schemes, the 1-sigma and innovation records, all on the run clock
``t_s``. :meth:`Timeline.epoch` gives the latest row of each at or before a time (what a
vehicle would know then); the GNSS fixes are known from their delivery time
``t_deliver_s`` on. Built from a :class:`harness.pipeline.RunOutputs` or from a finished run
folder (:func:`load_run_folder`) without recomputing anything.
"""
from __future__ import annotations

import dataclasses

import json
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.lazy_module import LazyModule
from harness.telemetry.messages import FilterSnapshot

#: the live stream's sender plays chunks handed over as plain column arrays and imports
#: pandas only to read a run folder (--from) or a batch run
pd = LazyModule("pandas")

#: an accepted position-type update (GNSS position or pseudorange) this recent counts as
#: "aided" (absolute-position flags set); beyond it the estimate is coasting.
AIDING_TIMEOUT_S = 5.0
EPS_S = 1e-9

NAV_NEEDS = ("lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s", "roll_rad",
             "pitch_rad", "yaw_rad", "q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z", "w_ib_b_x_rad_s",
             "w_ib_b_y_rad_s", "w_ib_b_z_rad_s", "gps_week", "gps_tow_s")
TRUTH_NEEDS = ("lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s", "roll_rad",
               "pitch_rad", "yaw_rad", "q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z",
               "w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s", "f_ib_b_x_m_s2",
               "f_ib_b_y_m_s2", "f_ib_b_z_m_s2", "cas_m_s", "p_static_pa", "alt_pressure_m",
               "throttle_cmd_norm", "on_ground")
IMU_NEEDS = ("w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s", "f_ib_b_x_m_s2",
             "f_ib_b_y_m_s2", "f_ib_b_z_m_s2", "gyro_saturated", "accel_saturated")
GNSS_NEEDS = ("t_deliver_s", "lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s",
              "sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
              "fix_type", "num_sats", "hdop", "vdop")
SIGMA_NEEDS = ("sigma_n_m", "sigma_e_m", "sigma_d_m")
INNOVATION_NEEDS = ("t_update_s", "kind", "channel", "ratio", "accepted")


class Row(Mapping):
    """One row of a :class:`Table` as a read-only mapping of plain Python values; ``t_s``
    is the row's time."""

    __slots__ = ("_cols", "_i")

    def __init__(self, cols: dict, i: int):
        self._cols, self._i = cols, i

    def __getitem__(self, key):
        v = self._cols[key][self._i]
        return v.item() if isinstance(v, np.generic) else v

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)


def frame_columns(df, index: bool = True) -> dict:
    """A DataFrame as plain column arrays (``df[c].to_numpy()``), its index as ``t_s``
    (``index``): how the live pipeline hands its chunks to the stream's sender, which
    then needs no pandas (categorical and string columns become object arrays)."""
    cols = {c: df[c].to_numpy() for c in df.columns}
    if index:
        cols["t_s"] = np.asarray(df.index, dtype=float)
    return cols


def n_rows(table) -> int:
    """Rows of a DataFrame or of a :func:`frame_columns` mapping."""
    if isinstance(table, Mapping):
        return len(next(iter(table.values()))) if table else 0
    return len(table)


class Table:
    """A DataFrame indexed by ``t_s`` (or its :func:`frame_columns`) as column arrays, for
    fast 'latest row at t' access."""

    def __init__(self, df, name: str, needs: tuple[str, ...] = ()):
        cols = dict(df) if isinstance(df, Mapping) else frame_columns(df)
        missing = [c for c in needs if c not in cols]
        if missing:
            raise ValueError(f"{name}: missing columns {missing} needed by the telemetry "
                             f"stream (have {list(cols)[:8]}...)")
        t = np.asarray(cols["t_s"], dtype=float)
        if t.size == 0:
            raise ValueError(f"{name}: no rows to stream")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise ValueError(f"{name}: index t_s must be strictly increasing")
        self.name, self.t = name, t
        cols["t_s"] = t
        self.cols = cols

    def __len__(self) -> int:
        return self.t.size

    def index_at(self, t_s: float) -> int:
        """Index of the last row at or before ``t_s`` (-1 if none)."""
        return int(np.searchsorted(self.t, t_s + EPS_S, side="right")) - 1

    def row(self, i: int) -> Row:
        return Row(self.cols, i)

    def at(self, t_s: float) -> Row | None:
        i = self.index_at(t_s)
        return None if i < 0 else Row(self.cols, i)


@dataclass(frozen=True)
class RunInfo:
    """The run's settings, exposed to the ground station as read-only parameters."""

    profile: str
    aircraft: str
    imu: str
    scheme: str
    seed: int
    imu_rate_hz: float
    gnss_rate_hz: float
    truth_rate_hz: float


@dataclass(frozen=True)
class Epoch:
    """What the vehicle knows at ``t_s``: the latest row of each record."""

    t_s: float
    nav: Row
    truth: Row
    imu: Row | None
    fix: Row | None  # latest delivered GNSS fix
    filter: FilterSnapshot
    home: Row


class _Innovations:
    """Per measurement update (t_update_s): largest |ratio| per group, any rejection; and
    the times of accepted position-type updates (for the 'aided' flag). From the
    innovations table or its :func:`frame_columns` (numpy only: the live sender has no
    pandas). A NaN ratio counts as absent (the largest of the others; NaN if all are),
    updates without a time are left out (as pandas' groupby-max did before)."""

    def __init__(self, df):
        cols = df if isinstance(df, Mapping) else frame_columns(df, index=False)
        missing = [c for c in INNOVATION_NEEDS if c not in cols]
        if missing:
            raise ValueError(f"innovations: missing columns {missing}")
        kind = np.asarray(cols["kind"]).astype(str)
        chan = np.asarray(cols["channel"]).astype(str)
        r = np.abs(np.asarray(cols["ratio"], dtype=float))
        pr = kind == "pr"
        groups = {"vel": np.isin(kind, ["vel", "rr", "zupt"]),
                  "pos_h": ((kind == "pos") & np.isin(chan, ["n", "e"])) | pr,
                  "pos_v": ((kind == "pos") & (chan == "d")) | pr}
        key = np.asarray(cols["t_update_s"], dtype=float)
        accepted = np.asarray(cols["accepted"]).astype(bool)
        order = np.argsort(key, kind="stable")
        order = order[~np.isnan(key[order])]
        self.t, start = np.unique(key[order], return_index=True)
        if order.size == 0:  # (reduceat needs a row)
            self.vel = self.pos_h = self.pos_v = np.empty(0)
            self.rejected = np.empty(0, dtype=bool)
        else:  # fmax: the larger, NaN only if both are
            self.vel, self.pos_h, self.pos_v = (
                np.fmax.reduceat(np.where(groups[g], r, 0.0)[order], start)
                for g in ("vel", "pos_h", "pos_v"))
            self.rejected = np.logical_or.reduceat(~accepted[order], start)
        aiding = np.isin(kind, ["pos", "pr"]) & accepted
        self.t_aided = np.sort(key[aiding])

    def snapshot(self, t_s: float, sigma: Row | None) -> FilterSnapshot:
        i = int(np.searchsorted(self.t, t_s + EPS_S, side="right")) - 1
        j = int(np.searchsorted(self.t_aided, t_s + EPS_S, side="right")) - 1
        aided = j >= 0 and t_s - self.t_aided[j] <= AIDING_TIMEOUT_S
        if i < 0:
            return FilterSnapshot(sigma=sigma, aided=aided)
        return FilterSnapshot(sigma=sigma, vel_ratio=float(self.vel[i]),
                              pos_h_ratio=float(self.pos_h[i]), pos_v_ratio=float(self.pos_v[i]),
                              rejected=bool(self.rejected[i]), aided=aided)


class Timeline:
    def __init__(self, nav: pd.DataFrame, truth: pd.DataFrame, imu: pd.DataFrame,
                 gnss: pd.DataFrame, info: RunInfo, sigma: pd.DataFrame | None = None,
                 innovations: pd.DataFrame | None = None):
        self.info = info
        self.nav = Table(nav, "nav", NAV_NEEDS)
        self.truth = Table(truth, "truth", TRUTH_NEEDS)
        self.imu = Table(imu, "imu", IMU_NEEDS)
        missing = [c for c in GNSS_NEEDS if c not in gnss.columns]
        if missing:
            raise ValueError(f"gnss: missing columns {missing} needed by the telemetry stream")
        fixes = gnss.sort_values("t_deliver_s", kind="stable")
        self.fixes = {c: fixes[c].to_numpy() for c in fixes.columns}
        self.fixes["t_s"] = np.asarray(fixes.index, dtype=float)
        self.t_deliver = fixes["t_deliver_s"].to_numpy(dtype=float)
        self.sigma = Table(sigma, "sigma", SIGMA_NEEDS) if sigma is not None and len(sigma) \
            else None
        self._innov = (_Innovations(innovations) if innovations is not None
                       and len(innovations) else None)
        self.home = self.nav.row(0)

    @property
    def t_start(self) -> float:
        return float(self.nav.t[0])

    @property
    def t_end(self) -> float:
        return float(self.nav.t[-1])

    @property
    def nav_period_s(self) -> float:
        return float(np.median(np.diff(self.nav.t))) if len(self.nav) > 1 else 0.01

    def fix(self, k: int) -> Row:
        """The k-th fix in delivery order."""
        return Row(self.fixes, k)

    # what the driver asks (a live timeline answers the same, waiting for its producer)
    def first_fix_index(self, t_s: float) -> int:
        """Index of the first fix delivered at or after ``t_s``."""
        return int(np.searchsorted(self.t_deliver, t_s - EPS_S, side="left"))

    def fix_delivery(self, k: int) -> float:
        """Delivery time of the k-th fix (inf: there is none)."""
        return float(self.t_deliver[k]) if k < self.t_deliver.size else math.inf

    def fix_delivery_by(self, k: int, t_s: float) -> float:
        """Delivery time of the k-th fix (inf: none); a live timeline answers it without
        waiting for production beyond ``t_s``."""
        return self.fix_delivery(k)

    def end_at(self, t_s: float) -> float:
        """The run's last navigation time (a live timeline: inf while it goes on)."""
        return self.t_end

    def latest_fix(self, t_s: float) -> Row | None:
        k = int(np.searchsorted(self.t_deliver, t_s + EPS_S, side="right")) - 1
        return None if k < 0 else Row(self.fixes, k)

    def filter_at(self, t_s: float) -> FilterSnapshot:
        sig = self.sigma.at(t_s) if self.sigma is not None else None
        if self._innov is None:
            return FilterSnapshot(sigma=sig, aided=sig is not None)
        return self._innov.snapshot(t_s, sig)

    def epoch(self, t_s: float) -> Epoch:
        nav = self.nav.at(t_s) or self.nav.row(0)
        truth = self.truth.at(t_s) or self.truth.row(0)
        return Epoch(t_s, nav, truth, self.imu.at(t_s), self.latest_fix(t_s),
                     self.filter_at(t_s), self.home)


# ------------------------------------------------------------------------------ builders
def timeline_from_run(truth: pd.DataFrame, run, info: RunInfo) -> Timeline:
    """From :func:`harness.pipeline.run_navigation`'s RunOutputs."""
    res = run.result
    return Timeline(res.nav, truth, run.sensors.imu, run.sensors.gnss, info,
                    sigma=res.sigma, innovations=res.innovations)


RUN_FILES = ("imu.parquet", "gnss.parquet", "nav.parquet", "config.toml")
#: a simulated run also has truth.parquet; a recorded one (`harness process`) has none and
#: streams a stand-in made from its own estimate (:func:`truth_standin`)


def check_run_folder(path: str | Path) -> Path:
    """The folder, if it holds what a replay needs; else a ValueError saying what is not."""
    folder = Path(path)
    if not folder.is_dir():
        raise ValueError(f"--from {folder}: not a folder (expected a run folder written by "
                         f"`harness fly PROFILE --scheme free --imu CLASS --out DIR`)")
    missing = [f for f in RUN_FILES if not (folder / f).is_file()]
    if missing:
        raise ValueError(f"--from {folder}: missing {', '.join(missing)} (a run folder from "
                         f"`harness fly PROFILE --scheme ... --out DIR` has them all)")
    return folder


def truth_standin(nav: pd.DataFrame, imu: pd.DataFrame) -> pd.DataFrame:
    """The TRUTH_NEEDS columns of a recorded run, which has no truth: the navigation
    estimate itself for the state, the IMU's specific force interpolated at the nav epochs,
    air data from the estimate (calibrated airspeed = ground speed, no wind known; static
    pressure = ISA at the estimated height, pressure altitude = that height), throttle 0
    and not on the ground. SIM_STATE then repeats the estimate: it is not truth."""
    from harness.sensors.propagation import isa_pressure_hpa

    t = np.asarray(nav.index, dtype=float)
    out = {c: nav[c].to_numpy(dtype=float) for c in TRUTH_NEEDS[:16]}
    t_imu = np.asarray(imu.index, dtype=float)
    for c in ("f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2"):
        out[c] = np.interp(t, t_imu, imu[c].to_numpy(dtype=float))
    out["cas_m_s"] = np.hypot(out["vn_m_s"], out["ve_m_s"])
    out["p_static_pa"] = 100.0 * isa_pressure_hpa(out["alt_m"])
    out["alt_pressure_m"] = out["alt_m"].copy()
    out["throttle_cmd_norm"] = np.zeros(t.size)
    out["on_ground"] = np.zeros(t.size, dtype=bool)
    return pd.DataFrame(out, index=nav.index)[list(TRUTH_NEEDS)]


def _rate_hz(table: pd.DataFrame) -> float:
    t = np.asarray(table.index, dtype=float)
    return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0


def read_run_info(path: str | Path) -> RunInfo:
    """The run's settings from a run folder's config.toml (and metrics.json), without
    reading its tables: known at once, so that rates and parameters are right during
    boot."""
    folder = check_run_folder(path)
    try:
        with open(folder / "config.toml", "rb") as fh:
            cfg = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{folder / 'config.toml'}: not valid TOML: {exc}") from exc
    metrics = {}
    if (folder / "metrics.json").is_file():
        metrics = json.loads((folder / "metrics.json").read_text())
    sensors = cfg.get("sensors", {})
    info = RunInfo(
        profile=str(cfg.get("profile", {}).get("name", metrics.get("profile", "?"))),
        aircraft=str(cfg.get("aircraft", {}).get("name", metrics.get("aircraft", "?"))),
        imu=str(metrics.get("imu", sensors.get("imu_spec", {}).get("name", "?"))),
        scheme=str(metrics.get("scheme", cfg.get("scheme", "free"))),
        seed=int(metrics.get("seed", cfg.get("seed", 0))),
        imu_rate_hz=float(sensors.get("imu_rate_hz", 0.0)),
        gnss_rate_hz=float(sensors.get("gnss", {}).get("rate_hz", 0.0)),
        truth_rate_hz=float(cfg.get("truth_rate_hz", 0.0)))
    if not info.imu_rate_hz:  # a recorded run's config.toml has no [sensors]: its tables'
        info = dataclasses.replace(  # median rates (their time index only is read)
            info, imu_rate_hz=_rate_hz(pd.read_parquet(folder / "imu.parquet", columns=[])),
            gnss_rate_hz=_rate_hz(pd.read_parquet(folder / "gnss.parquet", columns=[])))
    return info


def load_run_folder(path: str | Path) -> Timeline:
    """A finished run folder (``harness fly PROFILE --scheme ... --out DIR``) as a Timeline.
    Needs truth/imu/gnss/nav.parquet and config.toml; sigma/innovations.parquet and
    metrics.json are used when present."""
    folder = check_run_folder(path)
    info = read_run_info(folder)

    def opt(name):
        p = folder / name
        return pd.read_parquet(p) if p.is_file() else None
    nav, imu = pd.read_parquet(folder / "nav.parquet"), pd.read_parquet(folder / "imu.parquet")
    gnss = pd.read_parquet(folder / "gnss.parquet")
    truth = opt("truth.parquet")
    if truth is None:  # a recorded run (harness process): no truth, the estimate stands in
        truth = truth_standin(nav, imu)
    return Timeline(nav, truth, imu, gnss, info,
                    sigma=opt("sigma.parquet"), innovations=opt("innovations.parquet"))
