"""Random streams for the sensor emulators: one ``numpy.random.Generator`` per consumer.

Every stream is a child of ``np.random.SeedSequence(seed)``. ``SeedSequence.spawn`` numbers
its children 0, 1, 2, ... and child ``i`` depends only on the seed and on ``i`` (its spawn
key), never on how many siblings exist. :data:`SENSOR_STREAMS` fixes the index of each name,
so adding a consumer (append it at the end, never reorder) leaves every other stream
bit-identical: adding GNSS does not change the IMU noise.
"""
from __future__ import annotations

import numpy as np

#: Stream names in their fixed spawn order. Append new names at the end only.
SENSOR_STREAMS: tuple[str, ...] = ("imu", "gnss", "air_data", "magnetometer", "nav_init")


def sensor_rngs(seed: int) -> dict[str, np.random.Generator]:
    """Return ``{name: Generator}`` for every name in :data:`SENSOR_STREAMS`.

    ``seed`` must be a non-negative integer (it is recorded in the run's config). The
    ``"imu"`` generator feeds :func:`harness.sensors.imu.emulate_imu`, ``"gnss"`` feeds
    :func:`harness.sensors.gnss.emulate_gnss` (which splits it further into fix noise,
    receiver clock, pseudorange noise, multipath and C/N0 streams).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(
            f"seed: expected a non-negative integer, got {seed!r}; pass e.g. --seed 1"
        )
    children = np.random.SeedSequence(int(seed)).spawn(len(SENSOR_STREAMS))
    return {name: np.random.Generator(np.random.PCG64(ss))
            for name, ss in zip(SENSOR_STREAMS, children)}
