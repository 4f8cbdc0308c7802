"""The stages chained as plain function calls: truth -> sensors (-> nav, later issues)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pandas as pd

from harness.config import AircraftConfig
from harness.sensors.gnss import emulate_gnss
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.imu import ImuInstance, emulate_imu
from harness.sensors.presets import ImuSpec, load_imu_spec
from harness.nav.schemes import NavResult
from harness.sensors.streams import sensor_rngs


@dataclass(frozen=True)
class SensorOutputs:
    imu: pd.DataFrame
    gnss: pd.DataFrame
    gnss_raw: pd.DataFrame
    imu_spec: ImuSpec
    imu_instance: ImuInstance
    gnss_config: GnssConfig
    seed: int
    #: per channel and epoch tracking log (GnssConfig.model == "tracking" only)
    tracking: pd.DataFrame | None = None
    #: the tracking receiver (tracking_stream.TrackingStream; GnssConfig.model ==
    #: "tracking" only): the deep scheme runs its own clone of the channel bank on the
    #: same signal (live: a signal that grows with the flight)
    receiver: object | None = None


def emulate_sensors(truth: pd.DataFrame, aircraft: AircraftConfig, imu: str | ImuSpec,
                    gnss_cfg: GnssConfig, seed: int, imu_rate_hz: float = 200.0) -> SensorOutputs:
    """Emulate the IMU (at the IMU lever arm already built into the truth) and the GNSS
    receiver (at the aircraft's antenna) from one run seed, one random stream each."""
    spec = imu if isinstance(imu, ImuSpec) else load_imu_spec(imu)
    rngs = sensor_rngs(seed)
    imu_df, inst = emulate_imu(truth, spec, rngs["imu"], rate_hz=imu_rate_hz)
    if gnss_cfg.model == "tracking":  # same streams as emulate_gnss, plus the tracking log
        from harness.sensors.tracking import emulate_gnss_tracking

        trk = emulate_gnss_tracking(truth, gnss_cfg, aircraft.gnss_antenna_b_m, rngs["gnss"])
        return SensorOutputs(imu_df, trk.fixes, trk.raw, spec, inst, gnss_cfg, seed, trk.frame,
                             trk.receiver)
    fixes, raw = emulate_gnss(truth, gnss_cfg, aircraft.gnss_antenna_b_m, rngs["gnss"])
    return SensorOutputs(imu_df, fixes, raw, spec, inst, gnss_cfg, seed)


def instance_table(inst: ImuInstance) -> dict:
    """The drawn sensor's actual error parameters, for the run's config (truth side)."""
    out = {}
    for name in getattr(inst, "__dataclass_fields__", {}):
        if name == "spec":  # recorded separately as imu_spec
            continue
        v = getattr(inst, name)
        out[name] = v.tolist() if hasattr(v, "tolist") else v
    return out


@dataclass(frozen=True)
class RunOutputs:
    """Everything one (truth, IMU class, scheme, seed) run produced."""

    sensors: SensorOutputs
    result: NavResult
    errors: pd.DataFrame
    errors_smoothed: pd.DataFrame | None
    metrics: dict


def receiver_config(scheme, gnss_cfg: GnssConfig) -> GnssConfig:
    """The GNSS config a scheme's sensors need: a scheme that needs the tracking receiver
    (``"receiver"`` in its ``needs``, e.g. deep) gets ``model = "tracking"``."""
    from harness.nav.coupling import coupling_class

    cls = coupling_class(scheme) if isinstance(scheme, str) else type(scheme)
    if "receiver" in getattr(cls, "needs", ()) and gnss_cfg.model != "tracking":
        return dataclasses.replace(gnss_cfg, model="tracking")
    return gnss_cfg


def run_navigation(truth: pd.DataFrame, aircraft: AircraftConfig, imu: str | ImuSpec,
                   scheme: str, seed: int, gnss_cfg: GnssConfig, imu_rate_hz: float = 100.0,
                   sensors: SensorOutputs | None = None, **nav_options) -> RunOutputs:
    """Sensors -> navigation -> scoring for one run on a given truth (the unit of work of
    ``harness fly --scheme``, ``harness compare`` and campaigns). ``nav_options`` go to
    :func:`harness.nav.navigate.navigate` (init, errors, gravity, ...)."""
    from analysis.scoring import nav_errors, run_metrics
    from harness.nav.navigate import navigate

    gnss_cfg = receiver_config(scheme, gnss_cfg)
    s = sensors or emulate_sensors(truth, aircraft, imu, gnss_cfg, seed, imu_rate_hz=imu_rate_hz)
    res = navigate(scheme, truth, s, aircraft, **nav_options)
    err = nav_errors(res.nav, truth)
    err_s = nav_errors(res.nav_smoothed, truth) if res.nav_smoothed is not None else None
    m = run_metrics(res, err, err_s, truth, s, imu=s.imu_spec.name, scheme=scheme, seed=seed)
    if s.gnss_config.jamming_js:  # position error against J/S, per jammer window
        from analysis.jamming_report import js_table

        m["jamming"] = js_table(err, s.gnss_config.jamming_js)
    if s.tracking is not None:  # the scalar receiver's lock events (the deep one: in info)
        from harness.nav.coupling.deep_track import lock_summary
        from harness.sensors.tracking import lock_events

        m["tracking_scalar"] = {"receiver": "scalar", **lock_summary(lock_events(s.tracking))}
    return RunOutputs(s, res, err, err_s, m)


def write_nav_outputs(out, run: RunOutputs, truth: pd.DataFrame, title: str) -> None:
    """The navigation part of a run folder (every file atomic): nav.parquet, errors.parquet,
    metrics.json, errors.png, track.png; for filter schemes also nav_smoothed.parquet,
    errors_smoothed.parquet, sigma.parquet, sigma_smoothed.parquet, innovations.parquet,
    states.parquet and filter.png (errors with their 3-sigma envelopes)."""
    from pathlib import Path

    from analysis.plots import error_figure, filter_figure, track_figure
    from harness.io import write_figure, write_json, write_parquet

    out = Path(out)
    res = run.result
    write_parquet(res.nav, out / "nav.parquet")
    write_parquet(run.errors, out / "errors.parquet")
    if res.nav_smoothed is not None:
        write_parquet(res.nav_smoothed, out / "nav_smoothed.parquet")
        write_parquet(run.errors_smoothed, out / "errors_smoothed.parquet")
        write_parquet(res.sigma, out / "sigma.parquet")
        write_parquet(res.sigma_smoothed, out / "sigma_smoothed.parquet")
        write_parquet(res.innovations, out / "innovations.parquet")
        write_parquet(res.states, out / "states.parquet")
        write_figure(filter_figure(run.errors, res.sigma, run.errors_smoothed, title),
                     out / "filter.png")
    for name, frame in res.frames.items():  # the scheme's own tables (deep: tracking)
        write_parquet(frame, out / f"{name}.parquet")
    write_json(run.metrics, out / "metrics.json")
    write_figure(error_figure(run.errors, title), out / "errors.png")
    write_figure(track_figure(truth, res.nav, title), out / "track.png")
