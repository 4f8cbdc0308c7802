"""Walk a timeline epoch by epoch, sending every stream when it is due, paced to the wall
clock on absolute times, serving the ground station while waiting."""
from __future__ import annotations

import math
from dataclasses import dataclass

from harness.telemetry import messages as m
from harness.telemetry.schedule import EPS_S, LinkBudget, Pacer
from harness.telemetry.streams import LinkStreams
from harness.telemetry.livefeed import LiveTimeline
from harness.telemetry.timeline import Timeline
from harness.telemetry.vehicle import Vehicle

MAX_WAIT_SLICE_S = 0.25  # longest single wait, so requests are served while pacing
ABSORB_SLACK_S = 0.005  # a live chunk is taken in a wait only with this much time to spare


@dataclass(frozen=True)
class PlayReport:
    t_start_s: float
    t_end_s: float
    wall_s: float  # wall time from the first to the last timeline event
    max_late_s: float
    mean_late_s: float
    events: int
    budget_wait_s: float = 0.0  # wall time spent waiting for the link budget
    max_late_at_s: float | None = None  # run time of the latest event


def play(timeline: Timeline | LiveTimeline, vehicle: Vehicle, streams: LinkStreams, pacer: Pacer,
         duration_s: float | None = None, progress=None,
         budget: LinkBudget | None = None) -> PlayReport:
    """Stream ``timeline`` from its start for ``duration_s`` of run time (all of it by
    default), each link at its own rates, no link above ``budget`` (bytes/s) if given: the
    stream then plays slower than ``pacer``'s speed when the link cannot carry it.
    ``progress``: an object with ``update(dt_s)`` (tqdm) or None."""
    t0 = timeline.t_start
    t_limit = math.inf if duration_s is None else t0 + duration_s
    streams.attach(timeline)
    k_fix = timeline.first_fix_index(t0)
    if vehicle.responder is not None:
        vehicle.responder.t_now = t0
    vehicle.start_timeline(t0)
    streams.set_epoch(timeline.epoch(t0))
    vehicle.send(m.statustext(
        f"harness {timeline.info.profile} {timeline.info.aircraft} {timeline.info.imu} "
        f"{timeline.info.scheme} seed {timeline.info.seed}"))

    absorb = getattr(timeline, "absorb", None)  # a live timeline's produced chunks

    def poll(remaining_s: float) -> None:
        vehicle.poll(min(remaining_s, MAX_WAIT_SLICE_S))

    def wait(remaining_s: float) -> None:
        # take a produced chunk while there is slack, not at a deadline when it is needed
        if absorb is not None and remaining_s > ABSORB_SLACK_S and absorb():
            return
        poll(remaining_s)

    m.prepare()  # (already done during boot by harness stream: then free)
    pacer.wait = wait
    if absorb is not None:  # waiting for the producer, the vehicle serves the station
        timeline.idle = poll
    pacer.start(t0)
    if budget is not None:
        budget.start(vehicle.max_link_bytes())
    t_prev, events, wall_first, wall_last = t0, 0, None, None
    while True:
        t_due = streams.next_due()
        t = min(t_due, timeline.fix_delivery_by(k_fix, t_due))
        if t > t_limit + EPS_S or t > timeline.end_at(t) + EPS_S:
            break
        pacer.wait_until(t)
        wall_last = pacer.clock()
        wall_first = wall_last if wall_first is None else wall_first
        k_fix = _send_event(t, timeline, vehicle, streams, k_fix)
        vehicle.poll(0.0)
        if budget is not None:
            budget.wait(vehicle.max_link_bytes(), wait)
        events += 1
        if progress is not None:
            progress.update(t - t_prev)
        t_prev = t
    vehicle.flush_replies()
    n = max(pacer.n, 1)
    return PlayReport(t0, t_prev, (wall_last - wall_first) if wall_first is not None else 0.0,
                      pacer.max_late_s, pacer.sum_late_s / n, events,
                      budget.waited_s if budget is not None else 0.0, pacer.max_late_at_s)


def _send_event(t: float, timeline: Timeline, vehicle: Vehicle, streams: LinkStreams,
                k_fix: int) -> int:
    """Send what is due at ``t``: each stream built once, to the links it is due on; the
    fixes delivered by ``t`` to the links that take GPS_RAW_INT at each fix. Returns the
    index of the next fix to deliver."""
    vehicle.set_time(t)
    epoch = timeline.epoch(t)
    streams.set_epoch(epoch)
    for name, links in streams.pop_due(t):
        vehicle.send(streams.of(links[0] if links else None).build(name, epoch), links=links)
    while timeline.fix_delivery_by(k_fix, t) <= t + EPS_S:
        links = streams.gps_on_fix_links()
        if links:
            vehicle.send(m.gps_raw_int(timeline.fix(k_fix)), links=links)
        k_fix += 1
    return k_fix

