"""Issue 15, wrong data: every number is range-checked at load, before anything flies, and
refused with exit 2 naming the file or flag, the key, the value and the allowed range."""
from __future__ import annotations

import pytest

from harness.config import load_aircraft, load_profile
from hardening.helpers import LEVEL_SHORT, harness, one_line_error, profile

# (profile keyword arguments, key named in the message, allowed range in the message)
BAD_PROFILES = [
    ({"lat": 123}, "lat_deg", "-90 to 90 deg"),
    ({"maneuver": 'type = "level"\nduration_s = -5'}, "duration_s", "> 0 s"),
    ({"maneuver": 'type = "level"\nduration_s = 0'}, "duration_s", "> 0 s"),
    ({"maneuver": 'type = "level"\nduration_s = inf'}, "duration_s", "> 0 s"),
    ({"maneuver": 'type = "level"\nduration_s = nan'}, "duration_s", "> 0 s"),
    ({"settings": "truth_rate_hz = 1e6"}, "truth_rate_hz", "10 to 2000 Hz"),
    ({"settings": "truth_rate_hz = 0"}, "truth_rate_hz", "10 to 2000 Hz"),
    ({"settings": "control_rate_hz = 0"}, "control_rate_hz", "10 to 1000 Hz"),
    ({"settings": "seed = -1"}, "seed", ">= 0"),
    ({"settings": "sim_substeps = 0"}, "sim_substeps", "1 to 100"),
    ({"cas": -50}, "cas_kt", "> 0 kt"),
]


@pytest.mark.parametrize("kw,key,allowed", BAD_PROFILES, ids=[b[1] + str(i) for i, b in
                                                             enumerate(BAD_PROFILES)])
def test_bad_profile_numbers_are_refused_at_load(tmp_path, kw, key, allowed):
    path = profile(tmp_path, **kw)
    with pytest.raises(ValueError) as e:
        load_profile(str(path))
    msg = str(e.value)
    assert str(path) in msg and f"'{key}'" in msg and allowed in msg


def test_a_bad_profile_number_is_exit_2_and_nothing_is_written(tmp_path):
    path = profile(tmp_path, lat=123)
    out = tmp_path / "out"
    r = harness("fly", path, "--truth-only", "--quiet", "--out", out)
    assert r.returncode == 2
    assert "lat_deg" in one_line_error(r)
    assert not out.exists()


# (flags, flag named in the message, allowed range in the message)
BAD_FLAGS = [
    (["fly", LEVEL_SHORT, "--truth-only", "--truth-rate-hz", "0"], "--truth-rate-hz", "10 to 2000"),
    (["fly", LEVEL_SHORT, "--truth-only", "--truth-rate-hz", "-5"], "--truth-rate-hz", "10 to 2000"),
    (["fly", LEVEL_SHORT, "--truth-only", "--truth-rate-hz", "1e6"], "--truth-rate-hz",
     "10 to 2000"),
    (["fly", LEVEL_SHORT, "--sensors-only", "--gnss-rate-hz", "0"], "--gnss-rate-hz", "1 to 20"),
    (["fly", LEVEL_SHORT, "--sensors-only", "--imu-rate-hz", "0"], "--imu-rate-hz", "1 to 2000"),
    (["fly", LEVEL_SHORT, "--sensors-only", "--imu-rate-hz", "7"], "--imu-rate-hz", "divide"),
    (["fly", LEVEL_SHORT, "--sensors-only", "--gnss-outage", "1e9:10"], "--gnss-outage",
     "allowed start: 0 to"),
    (["compare", LEVEL_SHORT, "--workers", "0"], "--workers", ">= 1"),
    (["compare", LEVEL_SHORT, "--runs", "0"], "--runs", ">= 1"),
    (["compare", LEVEL_SHORT, "--gnss-outage", "1e9:10"], "--gnss-outage", "allowed start"),
    (["campaign", "tests/campaign/tiny.toml", "--workers", "0"], "--workers", ">= 1"),
    (["nightly", "tests/campaign/tiny.toml", "--workers", "-2"], "--workers", ">= 1"),
    (["history", "--last", "0"], "--last", ">= 1"),
    (["history", "--last", "-1"], "--last", ">= 1"),
]


@pytest.mark.parametrize("argv,flag,allowed", BAD_FLAGS,
                         ids=[f"{b[0][0]}{b[1]}{i}" for i, b in enumerate(BAD_FLAGS)])
def test_bad_flags_are_exit_2_before_anything_runs(tmp_path, argv, flag, allowed):
    from hardening.helpers import ROOT

    out = tmp_path / "out"
    extra = ["--out", out] if argv[0] in ("fly", "compare", "campaign", "nightly") else []
    r = harness(*argv, *extra, "--quiet" if argv[0] != "history" else "--name=x",
                cwd=ROOT)
    assert r.returncode == 2, r.stderr
    msg = one_line_error(r)
    assert flag in msg and allowed in msg, msg
    assert not out.exists(), "something was written before the input was checked"


ENVELOPE = [
    ({"cas": 400}, "outside the envelope", "158.0 kt (vne_cas)"),
    ({"alt": 20000}, "above the ceiling", "4200 m"),
    ({"maneuver": 'type = "turn"\nbank_deg = 70\nheading_change_deg = 90'}, "beyond max_bank",
     "60.0 deg"),
    ({"maneuver": 'type = "roller_coaster"\nnz_min_g = 0.5\nnz_max_g = 5'}, "load factor",
     "3.8 g"),
]


@pytest.mark.parametrize("kw,what,limit", ENVELOPE, ids=[e[1] for e in ENVELOPE])
def test_envelope_violations_are_bad_input_before_flying(tmp_path, kw, what, limit):
    from harness.config import check_envelope

    path = profile(tmp_path, **kw)
    with pytest.raises(ValueError) as e:
        check_envelope(load_profile(str(path)), load_aircraft("c172x"))
    assert what in str(e.value) and limit in str(e.value) and str(path) in str(e.value)


def test_an_envelope_violation_is_exit_2_for_fly_and_campaign(tmp_path):
    path = profile(tmp_path, name="fast", cas=400)
    r = harness("fly", path, "--truth-only", "--quiet", "--out", tmp_path / "out")
    assert r.returncode == 2 and "vne_cas" in one_line_error(r)
    assert not (tmp_path / "out").exists()
    matrix = tmp_path / "m.toml"
    matrix.write_text(f'name = "m"\nprofiles = ["{path}"]\nimu = ["tactical"]\n'
                      'schemes = ["free"]\nseeds = [1]\n[outage_scenarios]\nnone = []\n')
    r = harness("campaign", matrix, "--no-history", "--quiet", "--out", tmp_path / "c")
    assert r.returncode == 2 and "vne_cas" in one_line_error(r)
    assert not (tmp_path / "c").exists()


def test_every_shipped_profile_is_inside_its_aircraft_envelope():
    from harness.config import check_envelope, list_profiles

    for name in list_profiles():
        p = load_profile(name)
        check_envelope(p, load_aircraft(p.aircraft))
