"""The Coupling interface: what one way of combining the INS and the GNSS implements.

The filter loop (harness.nav.filter) owns the strapdown, the INS error model (the 15- or
21-state core), the Kalman filter, the gating and the feedback; a coupling scheme adds
what is its own:
    state layout   the extra error states after the INS core (``state_layout``/``layout``)
    noise          their process noise (``noise``), their initial covariance (``setup``)
    sensors        the streams it reads (``needs``: "imu", "gnss", "gnss_raw", ...)
    epochs         the measurement schedule (``epochs``: t_v index, t_deliver_s column)
    rows           per epoch the measurement sets (H, dz, R) from the INS state at t_v
                   (``measurements``), one set per channel or one for all
    bookkeeping    per-epoch hooks before the prediction (e.g. multipath sigma per
                   elevation) and after the feedback (e.g. a deep scheme driving its
                   receiver's NCOs from the corrected INS: ``after_epoch``)
    outputs        its columns in sigma.parquet and states.parquet; optionally
                   ``extra_info`` (metrics.json entries) and ``extra_frames`` (run-folder
                   tables, e.g. the deep receiver's tracking.parquet) after the run
``FilterView`` lists what of the filter's working state a scheme may read or change.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import numpy as np
import pandas as pd

from harness.nav.error_model import N_CORE, N_CORE_SF, NoiseModel, StateLayout

if TYPE_CHECKING:
    from harness.nav.measurements import Measurement


@dataclass(frozen=True)
class EpochState:
    """The INS state at one epoch's time of validity (IMU point, ECEF) and the epoch."""

    t_valid_s: float
    row: int               # row of the epoch table (``Coupling.epochs``)
    C_eb: np.ndarray
    v_e_m_s: np.ndarray
    r_e_m: np.ndarray
    w_ib_b_rad_s: np.ndarray  # corrected body rate
    lever_b_m: np.ndarray     # IMU -> antenna, body axes


class FilterView(Protocol):
    """The filter's working state a scheme sees (harness.nav.filter._Pass)."""

    kf: object              # filterpy KalmanFilter: x (n, 1), P (n, n)
    lay: StateLayout
    em: object              # harness.nav.error_model.ErrorModel
    opts: object            # harness.nav.filter.FilterOptions
    sensors: object         # harness.pipeline.SensorOutputs
    counts: dict            # the run's bookkeeping (metrics.json)
    fx: np.ndarray          # fix table: lat, lon, alt, vn, ve, vd per epoch row
    fix_ok: np.ndarray      # per epoch row: a valid 3-D fix
    ins: object             # harness.nav.strapdown.SegmentIntegrator (C_out, v_out, r_out
    #                         per IMU sample up to ins.k; the deep scheme's NCO predictions)
    t: np.ndarray           # IMU sample times (s)
    lever: np.ndarray       # IMU -> antenna lever arm (body axes, m)


@runtime_checkable
class Coupling(Protocol):
    """One coupling scheme. To add a scheme, implement this and register the class in
    harness.nav.coupling.COUPLINGS. One instance serves one run (it may keep run state)."""

    name: ClassVar[str]
    filtered: ClassVar[bool]          # False: no filter (the strapdown alone)
    needs: ClassVar[frozenset[str]]   # sensor streams read: "imu", "gnss", "gnss_raw"
    fix_kinds: ClassVar[frozenset[str]]  # measurement kinds counted as "fixes used"

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True) -> StateLayout:
        """The layout with (``extra``) or without the scheme's optional extra states."""

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        """The layout for this run's sensors."""

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        """The filter's noise model with the scheme's extra-state noise filled in."""

    def setup(self, filt: FilterView, P0: np.ndarray) -> None:
        """Once, before the first epoch: extra-state P0 blocks, measurement inputs."""

    def epochs(self, sensors) -> pd.DataFrame:
        """The measurement epochs: index t_v (s), column t_deliver_s, and the fix columns
        (the filter's ground alignment and heading reset use the fixes)."""

    def before_predict(self, filt: FilterView, t_valid_s: float) -> None:
        """Per epoch, before the prediction to it (e.g. noise that depends on the sky)."""

    def measurements(self, filt: FilterView, ep: EpochState) -> list[Measurement]:
        """The epoch's measurement sets (dz = predicted - measured = H x + noise)."""

    def after_epoch(self, filt: FilterView, j: int) -> None:
        """Per epoch, after the update and the feedback (the corrected INS is in filt)."""

    def sigma_columns(self, lay: StateLayout, sd: np.ndarray) -> dict[str, np.ndarray]:
        """Extra sigma.parquet columns from the (J, n) state 1-sigmas."""

    def state_columns(self, lay: StateLayout, x: np.ndarray) -> dict[str, np.ndarray]:
        """Extra states.parquet columns from the (J, n) state estimates."""


class CouplingBase:
    """Defaults for the optional parts (no extra states, no hooks, no extra columns)."""

    filtered: ClassVar[bool] = True
    needs: ClassVar[frozenset[str]] = frozenset({"imu", "gnss"})
    fix_kinds: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def state_layout(cls, scale_factors: bool, extra: bool = True) -> StateLayout:
        return StateLayout(ins_states(scale_factors), scale_factors, -1, -1)

    def layout(self, scale_factors: bool, sensors) -> StateLayout:
        return self.state_layout(scale_factors)

    def noise(self, sensors, base: NoiseModel) -> NoiseModel:
        return base

    def setup(self, filt, P0) -> None:
        pass

    def epochs(self, sensors) -> pd.DataFrame:
        return sensors.gnss

    def before_predict(self, filt, t_valid_s: float) -> None:
        pass

    def measurements(self, filt, ep: EpochState) -> list:
        return []

    def after_epoch(self, filt, j: int) -> None:
        pass

    def sigma_columns(self, lay, sd) -> dict:
        return {}

    def state_columns(self, lay, x) -> dict:
        return {}

    def extra_info(self) -> dict:
        """Extra metrics.json entries after the run (e.g. a receiver's lock events)."""
        return {}

    def extra_frames(self) -> dict:
        """Extra run-folder tables after the run: {name: frame} -> name.parquet."""
        return {}


def ins_states(scale_factors: bool) -> int:
    """Size of the INS core (15, or 21 with scale factors)."""
    return N_CORE_SF if scale_factors else N_CORE
