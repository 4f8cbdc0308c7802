"""The fast flight loop (harness/flight/stepping.py, the tick writes) gives exactly the truth
of the plain loop it replaced: one property read after another, after every JSBSim step.

The reference here is that plain loop, kept in the test as an oracle and substituted for
TickPlan; the truth of both must be bit-identical (same bytes in every column), so no
tolerance is involved. A pinned hash of one flight would break with every change of the
autopilot (another part of issue 14), this comparison only when the fast path is wrong.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import harness.flight.fly as fly_mod
from harness.config import load_aircraft, load_profile
from harness.flight.jsbsim_model import HIGH_RATE_PROPS, RECORD_PROPS
from harness.flight.stepping import STATE_ONLY_PROPS, TickLog, TickPlan
from harness.flight.truth import HighRateIntegrator

PROFILES = Path(__file__).parent / "profiles"


class LoopTick:
    """The tick as a plain Python loop: every recorded property read at every sample,
    the high-rate ones after every step (the loop of `fly` before TickPlan)."""

    def __init__(self, run, n_samples, sub, hr_getters, getters):
        self.run, self.n_samples, self.sub = run, n_samples, sub
        self.hr_getters, self.getters = hr_getters, getters
        # fly_flat's layout: per sample, per step the high-rate reads, then every property
        n_hr = len(hr_getters) if hr_getters is not None else 0
        per_sample = sub * n_hr + len(getters)
        self.hr_idx = np.array([[s * per_sample + j * n_hr + c for c in range(n_hr)]
                                for s in range(n_samples) for j in range(sub)],
                               dtype=np.intp).reshape(-1, 6)
        self.rec_idx = np.array([[s * per_sample + sub * n_hr + c for c in range(len(getters))]
                                 for s in range(n_samples)], dtype=np.intp)

    def fly_flat(self):
        out = []
        for _ in range(self.n_samples):
            for _ in range(self.sub):
                self.run()
                if self.hr_getters is not None:
                    out.extend(g() for g in self.hr_getters)
            out.extend(g() for g in self.getters)
        return np.array(out, dtype=float)

    def fly(self):
        hr, rec = [], []
        for _ in range(self.n_samples):
            for _ in range(self.sub):
                self.run()
                if self.hr_getters is not None:
                    hr.append([g() for g in self.hr_getters])
            rec.append([g() for g in self.getters])
        return np.array(hr, dtype=float).reshape(-1, 6), np.array(rec, dtype=float)


class TickByTick(TickLog):
    """The rows written to the integrator and recorder after every tick (as before the
    batched TickLog)."""

    def __init__(self, plan, every):
        super().__init__(plan, 1)


def _same_bytes(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    assert a.index.to_numpy().tobytes() == b.index.to_numpy().tobytes()
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind in "fb":
            assert x.tobytes() == y.tobytes(), col
        else:
            assert list(x) == list(y), col


@pytest.mark.parametrize("profile,mode,vibration", [
    ("maneuvers_short", "integrated", True),   # turn, doublet, 3-2-1-1; mount vibration on
    ("level_short", "inverted", None),
])
def test_fast_loop_truth_is_bit_identical_to_the_plain_loop(monkeypatch, profile, mode,
                                                            vibration):
    prof = load_profile(str(PROFILES / f"{profile}.toml"))
    ac = load_aircraft("c172x")
    fast = fly_mod.fly(prof, ac, truth_increments=mode, vibration=vibration)
    monkeypatch.setattr(fly_mod, "TickPlan", LoopTick)
    monkeypatch.setattr(fly_mod, "TickLog", TickByTick)
    slow = fly_mod.fly(prof, ac, truth_increments=mode, vibration=vibration)
    # several 10 s blocks of the high-rate integrator and many ticks were crossed
    assert len(fast.truth) > 2500
    _same_bytes(fast.truth, slow.truth)
    assert [s["t_end_s"] for s in fast.segments] == [s["t_end_s"] for s in slow.segments]


class _FakeSim:
    """A stand-in for JSBSim: ``run`` advances a step counter, property j reads
    1000 * step + j, so every value says when and what was read."""

    def __init__(self):
        self.step = 0

    def run(self):
        self.step += 1
        return True

    def getter(self, j):
        return lambda: 1000.0 * self.step + j


@pytest.mark.parametrize("n_samples,sub,high_rate", [(4, 5, True), (4, 1, False), (1, 3, True)])
def test_tick_plan_reads_what_the_loop_reads(n_samples, sub, high_rate):
    sims = _FakeSim(), _FakeSim()
    hr_j = [RECORD_PROPS.index(n) for n in HIGH_RATE_PROPS]
    plans = []
    for cls, sim in zip((TickPlan, LoopTick), sims):
        getters = [sim.getter(j) for j in range(len(RECORD_PROPS))]
        hr = [getters[j] for j in hr_j] if high_rate else None
        plans.append(cls(sim.run, n_samples, sub, hr, getters))
    for _ in range(3):  # three ticks: the plan's buffer is reused
        (hr_a, rec_a), (hr_b, rec_b) = (p.fly() for p in plans)
        assert sims[0].step == sims[1].step
        assert hr_a.tobytes() == hr_b.tobytes() and hr_a.shape == (
            n_samples * sub if high_rate else 0, 6)
        state_only = np.isin(np.array(RECORD_PROPS), STATE_ONLY_PROPS)
        # every truth column as read by the loop; the controllers' properties at the tick's
        # end only (NaN before: no truth column uses them)
        assert rec_a[:, ~state_only].tobytes() == rec_b[:, ~state_only].tobytes()
        assert rec_a[-1].tobytes() == rec_b[-1].tobytes()
        assert np.isnan(rec_a[:-1, state_only]).all()


def test_integrator_write_in_ticks_equals_row_by_row():
    """HighRateIntegrator.write (a tick's rows at once) gives the bytes of row() per step,
    across its block boundaries (block = 7 intervals here)."""
    rng = np.random.default_rng(3)
    sub, n = 5, 5 * 40
    x = rng.normal(size=(n + 1, 6))
    a = HighRateIntegrator(sub, 1e-3, [0.3, -0.1, 0.2], block=7)
    b = HighRateIntegrator(sub, 1e-3, [0.3, -0.1, 0.2], block=7)
    for r in x:
        a.row()[:] = r
    b.row()[:] = x[0]
    for k in range(1, n + 1, 20):  # ticks of 4 samples
        b.write(x[k:k + 20])
    for u, v in zip(a.finish(), b.finish()):
        assert u.tobytes() == v.tobytes()


def test_chunked_flight_rows_are_the_batch_rows():
    """fly_chunks (the live stream's flight; ticks batched by TickLog, flushed before each
    chunk) hands out exactly the rows of fly, for a chunk length that is no multiple of
    the 100-tick batch nor of the integrator's block."""
    prof = load_profile(str(PROFILES / "level_20s.toml"))
    ac = load_aircraft("c172x")
    batch = fly_mod.fly(prof, ac).truth
    gen = fly_mod.fly_chunks(prof, ac, chunk_s=1.3, first_chunk_s=0.5)
    parts = list(gen)
    assert len(parts) > 10
    _same_bytes(pd.concat(parts), batch)
