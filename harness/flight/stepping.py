"""One control tick of JSBSim steps and property reads as a single flat call list.

Between two autopilot updates `fly` steps JSBSim ``n_samples * sub`` times and reads, after
every step, the high-rate properties (the integrated truth's body rate and force) and after
every ``sub``-th step the recorded row. Done in a Python loop, the interpreter's work per
read rivals JSBSim's own step (issue 14's speed requirement: `fly` at most 1.3 times
JSBSim alone). Here the tick is planned once: the calls (JSBSim's ``run`` and the property
nodes' ``get_double_value``) in their order, and for every value the place in the tick's
flat result it is taken from. One tick is then one C-level ``map`` over the call list into
a float array, and the high-rate rows and recorded rows are gathered from it by index.

Two reads are saved against the loop: a recorded property that is also a high-rate one is
taken from the high-rate read of the same step (the same property read twice without a
step in between is the same value), and the properties only the controllers need
(``STATE_ONLY_PROPS``: not columns of the truth) are read at the tick's last sample only;
the recorder's other rows hold NaN there. The values are exactly those of the loop, so the
truth is bit-identical.
"""
from __future__ import annotations

import math
from operator import call

import numpy as np

from harness.flight.jsbsim_model import HIGH_RATE_PROPS, RECORD_PROPS

# Recorded properties that no truth column uses (build_truth derives position and velocity
# from ECEF); only the controllers' FlightState reads them, once per tick.
STATE_ONLY_PROPS = ("velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
                    "position/h-agl-ft", "position/lat-geod-rad", "position/long-gc-rad",
                    "position/geod-alt-ft")


class TickPlan:
    """The calls of one control tick and where each recorded value comes from.

    ``run``: JSBSim's step; ``n_samples`` truth samples of ``sub`` steps each;
    ``hr_getters`` (None: nothing read per step, the inverted truth) the getters of
    HIGH_RATE_PROPS; ``getters`` those of RECORD_PROPS."""

    def __init__(self, run, n_samples: int, sub: int, hr_getters, getters):
        if n_samples < 1 or sub < 1:
            raise ValueError(f"TickPlan: n_samples {n_samples} and sub {sub} must be >= 1")
        self.n_samples, self.sub = int(n_samples), int(sub)
        self.calls: list = []
        hr_rows: list[list[int]] = []
        rec_rows: list[list[int]] = []
        hr_col = {name: j for j, name in enumerate(HIGH_RATE_PROPS)}
        for s in range(self.n_samples):
            for _ in range(self.sub):
                self.calls.append(run)
                if hr_getters is not None:
                    hr_rows.append(self._add(hr_getters))
            last = s == self.n_samples - 1
            row = []
            for name, getter in zip(RECORD_PROPS, getters):
                if hr_getters is not None and name in hr_col:
                    row.append(hr_rows[-1][hr_col[name]])
                elif name in STATE_ONLY_PROPS and not last:
                    row.append(-1)  # the NaN slot, appended after the calls
                else:
                    row.append(self._add([getter])[0])
            rec_rows.append(row)
        self.n_calls = len(self.calls)
        nan_slot = self.n_calls
        self.hr_idx = np.array(hr_rows, dtype=np.intp).reshape(-1, len(HIGH_RATE_PROPS))
        self.rec_idx = np.where(np.array(rec_rows, dtype=np.intp) < 0, nan_slot,
                                np.array(rec_rows, dtype=np.intp))
        # fly_flat(): the same calls and one more giving the NaN of the state-only slots
        self._flat_calls = self.calls + [_nan]
        self.n_flat = len(self._flat_calls)

    def fly_flat(self) -> np.ndarray:
        """Fly the tick and return its values in call order (length ``n_flat``): the
        high-rate rows are ``v[hr_idx]``, the recorded rows ``v[rec_idx]`` (JSBSim units)."""
        return np.fromiter(map(call, self._flat_calls), dtype=np.float64, count=self.n_flat)

    def _add(self, getters) -> list[int]:
        i = len(self.calls)
        self.calls.extend(getters)
        return list(range(i, i + len(getters)))

    def fly(self) -> tuple[np.ndarray, np.ndarray]:
        """Fly the tick: (high-rate rows (n_samples*sub, 6) or (0, 6), recorded rows
        (n_samples, len(RECORD_PROPS))), both in JSBSim units. ``run``'s return value (a
        bool) lands in slots nobody reads."""
        v = self.fly_flat()
        return v[self.hr_idx], v[self.rec_idx]

def _nan() -> float:
    return math.nan


class TickLog:
    """The flat values of the ticks flown since the last :meth:`flush`, written to the
    high-rate integrator and the recorder together every ``every`` ticks: the gathers
    and copies of a tick then run once per batch, over whole arrays. The integrator and
    the recorder see the same rows in the same order (their writes cross blocks exactly
    where per-tick writes would), so the truth is the same bytes."""

    def __init__(self, plan, every: int):
        self.plan, self.every = plan, max(int(every), 1)
        self.values: list[np.ndarray] = []
        self.maneuver: list[int] = []

    def add(self, v: np.ndarray, maneuver_index: int, hri, rec) -> None:
        self.values.append(v)
        self.maneuver.append(maneuver_index)
        if len(self.values) >= self.every:
            self.flush(hri, rec)

    def flush(self, hri, rec) -> None:
        """Write the logged ticks: high-rate rows to ``hri`` (None: none), recorded rows
        (with their maneuver index) to ``rec``."""
        if not self.values:
            return
        plan = self.plan
        flat = np.stack(self.values)
        if hri is not None:
            hri.write(flat[:, plan.hr_idx].reshape(-1, plan.hr_idx.shape[1]))
        rows = flat[:, plan.rec_idx].reshape(-1, plan.rec_idx.shape[1])
        rec.write_rows(rows, np.repeat(np.asarray(self.maneuver, dtype=np.int32),
                                       plan.rec_idx.shape[0]))
        self.values, self.maneuver = [], []
