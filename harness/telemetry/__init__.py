"""MAVLink telemetry out (live UDP, .tlog): the only package that imports pymavlink."""
