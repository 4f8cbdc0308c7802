"""Sensor emulators: IMU classes and presets, GNSS receiver (fixes and raw observables).

Public entry points (see each module for details):

- :mod:`harness.sensors.presets` -- ``ImuSpec``, ``load_imu_spec``, ``list_imu_specs``,
  ``bias_model`` (spec -> bias processes, shared with the filter), ``unmodelled_noise``
- :mod:`harness.sensors.imu` -- ``ImuInstance``, ``draw``, ``emulate_imu``
- :mod:`harness.sensors.gnss` -- ``GnssConfig``, ``parse_outage``, ``emulate_gnss``
- :mod:`harness.sensors.constellation` -- GPS almanac, satellite orbits, look angles, DOP
- :mod:`harness.sensors.world` -- the honest GNSS world (SISE, iono / tropo truth, multipath)
- :mod:`harness.sensors.streams` -- ``sensor_rngs``: one random stream per sensor
- :mod:`harness.sensors.columns` -- column-name constants of the sensor DataFrames

Importing this package has no side effects; submodules are imported on demand.
"""
