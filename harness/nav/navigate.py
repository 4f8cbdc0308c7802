"""``navigate(scheme, truth, sensors, aircraft, ...)``: run one navigation scheme."""
from __future__ import annotations

from harness.nav.free import InitialErrors, run_free
from harness.nav.schemes import NavResult, check_scheme


def navigate(scheme: str, truth, sensors, aircraft, init: str = "truth",
             errors: InitialErrors = InitialErrors(), gravity: str = "jsbsim",
             **filter_options) -> NavResult:
    """The NavResult of ``scheme`` ("free", "loose", "tight") over the emulated sensors."""
    check_scheme(scheme)
    lever = aircraft.imu_lever_arm_b_m
    if scheme == "free":
        if filter_options:
            raise ValueError(f"options {sorted(filter_options)} apply to filter schemes only")
        nav = run_free(truth, sensors.imu, lever, errors, gravity=gravity, init=init,
                       fixes=sensors.gnss, antenna_b_m=aircraft.gnss_antenna_b_m)
        return NavResult("free", nav)
    raise ValueError(f"scheme {scheme!r} is not implemented yet")
