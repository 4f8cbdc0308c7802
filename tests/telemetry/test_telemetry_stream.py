"""`harness stream --from RUN_DIR` into a pymavlink receiver on loopback: every message type
decodes, values match nav/truth/imu/gnss.parquet after unit scaling, counts match the tlog;
bad input exits 2 with a clear message."""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mav_helpers import GroundStation, StreamThread, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.earth import msl_altitude_m
from harness.cli import main
from harness.telemetry.tlog import read_tlog

TYPES = ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE", "ATTITUDE_QUATERNION",
         "GLOBAL_POSITION_INT", "VFR_HUD", "GPS_RAW_INT", "HIGHRES_IMU", "SCALED_PRESSURE",
         "HOME_POSITION", "SIM_STATE", "ESTIMATOR_STATUS", "EKF_STATUS_REPORT",
         "EXTENDED_SYS_STATE")
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


@pytest.fixture(scope="module")
def replay(run_dir, tmp_path_factory):
    """The 60 s run replayed at 20x real time to a receiver (3 s of wall time)."""
    tmp = tmp_path_factory.mktemp("replay")
    gs = GroundStation()
    try:
        rc = StreamThread(["stream", "--from", str(run_dir), "--to",
                           f"udpout:127.0.0.1:{gs.port}", "--speed", "20", "--unthrottled",
                           "--quiet",
                           "--tlog", str(tmp / "run.tlog"), "--summary",
                           str(tmp / "summary.json")]).join()
        gs.wait_for(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms == 60000, 5.0)
    finally:
        gs.close()
    return rc, gs, json.loads((tmp / "summary.json").read_text()), tmp / "run.tlog"


def at(df: pd.DataFrame, t_s: float) -> pd.Series:
    i = int(np.argmin(np.abs(df.index.to_numpy() - t_s)))
    assert abs(df.index[i] - t_s) < 1e-6, t_s
    return df.iloc[i]


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_every_message_type_decodes_and_counts_match(replay):
    rc, gs, summary, tlog = replay
    assert rc == 0
    assert set(TYPES) <= gs.types()
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for _, m in gs.msgs)
    assert not gs.bad
    # nothing lost: receiver == sent == tlog records == what pymavlink reads back
    assert len(gs.msgs) == summary["sent_total"] == summary["tlog_records"]
    assert len(read_tlog(tlog)) == summary["sent_total"]
    assert summary["send_errors"] == 0
    # rates over 0..60 s inclusive
    sent = summary["sent"]
    assert sent["ATTITUDE"] == 1201 and sent["ATTITUDE_QUATERNION"] == 1201
    assert sent["HIGHRES_IMU"] == 3001 and sent["GLOBAL_POSITION_INT"] == 601
    assert sent["SIM_STATE"] == 601 and sent["VFR_HUD"] == 241
    assert sent["SYS_STATUS"] == 61 and sent["HEARTBEAT"] >= 62  # + the boot heartbeat(s)
    assert sent["EXTENDED_SYS_STATE"] == 61
    landed = {m.landed_state for _, m in gs.msgs if m.get_type() == "EXTENDED_SYS_STATE"}
    assert landed == {mav.MAV_LANDED_STATE_IN_AIR}  # level_short: airborne throughout
    assert sent["GPS_RAW_INT"] == 60  # fixes delivered (t_s + 0.1 s latency) by 60 s
    assert summary["run_s"] == pytest.approx(60.0)
    # 60 s at 20x: the absolute-time pacer never plays ahead of its schedule (3 s); how far
    # behind it ends is the machine's load (6.05 s measured at load 20: reported only)
    assert summary["wall_s"] >= 3.0 - 0.05
    print(f"replay at 20x: {summary['wall_s']:.2f} s wall for 3.0 s scheduled")


def test_mavlogdump_reads_the_tlog_whole(replay):
    _, _, summary, tlog = replay
    r = subprocess.run([sys.executable, str(MAVLOGDUMP), str(tlog)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if "{" in x]
    assert len(lines) == summary["sent_total"]


def test_estimate_messages_match_nav_parquet(replay, run_frames):
    _, gs, _, _ = replay
    nav = run_frames["nav"]
    home = nav.iloc[0]
    gpi = gs.of("GLOBAL_POSITION_INT")
    assert len(gpi) == 601
    for g in gpi:
        r = at(nav, g.time_boot_ms / 1000)
        assert abs(g.lat * 1e-7 - math.degrees(r.lat_rad)) <= 0.5e-7 + 1e-12
        assert abs(g.lon * 1e-7 - math.degrees(r.lon_rad)) <= 0.5e-7 + 1e-12
        assert abs(g.alt / 1000 - msl_altitude_m(r.lat_rad, r.lon_rad, r.alt_m)) <= 0.0005
        assert abs(g.relative_alt / 1000 - (r.alt_m - home.alt_m)) <= 0.0005
        for v, col in ((g.vx, "vn_m_s"), (g.vy, "ve_m_s"), (g.vz, "vd_m_s")):
            assert abs(v / 100 - r[col]) <= 0.005
        assert abs(wrap(math.radians(g.hdg / 100) - r.yaw_rad)) <= math.radians(0.005)
    for a in gs.of("ATTITUDE"):
        r = at(nav, a.time_boot_ms / 1000)
        for got, col in ((a.roll, "roll_rad"), (a.pitch, "pitch_rad"), (a.yaw, "yaw_rad"),
                         (a.rollspeed, "w_ib_b_x_rad_s"), (a.yawspeed, "w_ib_b_z_rad_s")):
            assert abs(wrap(got - r[col])) <= 1e-6
    for q in gs.of("ATTITUDE_QUATERNION"):
        r = at(nav, q.time_boot_ms / 1000)
        assert np.allclose([q.q1, q.q2, q.q3, q.q4],
                           [r.q_nb_w, r.q_nb_x, r.q_nb_y, r.q_nb_z], atol=1e-7)
    h = gs.of("HOME_POSITION")[0]
    assert h.latitude == round(math.degrees(home.lat_rad) * 1e7)
    assert h.altitude == round(msl_altitude_m(home.lat_rad, home.lon_rad, home.alt_m) * 1000)
    st = gs.of("SYSTEM_TIME")[5]
    r = at(nav, st.time_boot_ms / 1000)
    gps_unix = 315964800 + r.gps_week * 604800 + r.gps_tow_s - 18
    assert abs(st.time_unix_usec / 1e6 - gps_unix) < 1e-6
    e = gs.of("ESTIMATOR_STATUS")[3]  # free inertial: no filter
    assert e.pos_horiz_accuracy == 0.0 and not e.flags & mav.ESTIMATOR_POS_HORIZ_ABS
    assert gs.of("EKF_STATUS_REPORT")[3].flags == mav.EKF_UNINITIALIZED


def test_truth_and_sensor_messages_match_parquet(replay, run_frames):
    _, gs, _, _ = replay
    truth, imu, gnss = run_frames["truth"], run_frames["imu"], run_frames["gnss"]
    sims = gs.of("SIM_STATE")
    hud = gs.of("VFR_HUD")
    for k, s in enumerate(sims):  # 10 Hz from t = 0, in order (loopback keeps the order)
        r = at(truth, k * 0.1)
        assert abs(s.lat_int * 1e-7 - math.degrees(r.lat_rad)) <= 0.5e-7 + 1e-12
        assert abs(s.alt - r.alt_m) <= 1e-3 and abs(s.roll - r.roll_rad) <= 1e-6
        assert abs(s.vn - r.vn_m_s) <= 1e-5 and abs(s.zacc - r.f_ib_b_z_m_s2) <= 1e-5
    for k, v in enumerate(hud):  # 4 Hz
        r = at(truth, k * 0.25)
        assert abs(v.airspeed - r.cas_m_s) <= 1e-5 and abs(v.climb + r.vd_m_s) <= 1e-5
        assert abs(v.alt - msl_altitude_m(r.lat_rad, r.lon_rad, r.alt_m)) <= 1e-3
    for p in gs.of("SCALED_PRESSURE"):
        r = at(truth, p.time_boot_ms / 1000)
        assert abs(p.press_abs * 100 - r.p_static_pa) <= 0.01
    for h in gs.of("HIGHRES_IMU"):
        r = at(imu, h.time_usec / 1e6)
        assert abs(h.xacc - r.f_ib_b_x_m_s2) <= 1e-5 and abs(h.zgyro - r.w_ib_b_z_rad_s) <= 1e-7
    raws = gs.of("GPS_RAW_INT")
    assert len(raws) == 60
    for g in raws:
        r = at(gnss, g.time_usec / 1e6)
        assert g.fix_type == 3 and g.satellites_visible == int(r.num_sats)
        assert abs(g.lat * 1e-7 - math.degrees(r.lat_rad)) <= 0.5e-7 + 1e-12
        assert abs(g.alt / 1000 - msl_altitude_m(r.lat_rad, r.lon_rad, r.alt_m)) <= 0.0005
        assert g.eph == round(r.hdop * 100) and g.v_acc == round(r.sigma_d_m * 1000)
        assert g.h_acc == round(math.hypot(r.sigma_n_m, r.sigma_e_m) * 1000)


def test_filter_run_folder_streams_sigma_and_ratios(run_dir, tmp_path):
    """A run folder with sigma.parquet / innovations.parquet (what loose/tight write): the
    replay's ESTIMATOR_STATUS carries the 1-sigma accuracies and test ratios."""
    from test_telemetry_messages import synthetic_filter_result

    from harness.telemetry import messages as m

    folder = tmp_path / "loose"
    shutil.copytree(run_dir, folder)
    frames = {k: pd.read_parquet(folder / f"{k}.parquet") for k in ("nav",)}
    res = synthetic_filter_result(frames)
    res.sigma.to_parquet(folder / "sigma.parquet")
    res.innovations.to_parquet(folder / "innovations.parquet")
    metrics = json.loads((folder / "metrics.json").read_text())
    metrics["scheme"] = "loose"
    (folder / "metrics.json").write_text(json.dumps(metrics))
    port = free_udp_port()  # nobody listens: the tlog still gets everything
    rc = main(["stream", "--from", str(folder), "--to", f"udpout:127.0.0.1:{port}",
               "--speed", "max", "--unthrottled", "--quiet", "--tlog", str(tmp_path / "l.tlog")])
    assert rc == 0
    msgs = read_tlog(tmp_path / "l.tlog")
    est = [x for x in msgs if x.get_type() == "ESTIMATOR_STATUS"]
    assert len(est) == 61
    e10 = est[10]  # t = 10 s
    assert e10.pos_horiz_accuracy == pytest.approx(5.0) and e10.pos_vert_accuracy == \
        pytest.approx(7.0)
    assert e10.pos_horiz_ratio == pytest.approx((2.0 / m.GATE_SIGMA) ** 2)
    assert e10.flags & mav.ESTIMATOR_POS_HORIZ_ABS
    ekf = [x for x in msgs if x.get_type() == "EKF_STATUS_REPORT"]
    assert ekf[10].velocity_variance == pytest.approx(1.5 / m.GATE_SIGMA)
    assert ekf[20].flags & mav.EKF_GPS_GLITCHING
    params = [x for x in msgs if x.get_type() == "STATUSTEXT"]
    assert "loose" in params[0].text


@pytest.mark.parametrize("argv, needle", [
    ([], "give a PROFILE"),
    (["no_such_profile"], "unknown profile"),
    (["{P}", "--aircraft", "zeppelin"], "unknown aircraft"),
    (["{P}", "--imu", "no_such_imu"], "no_such_imu"),
    (["{P}", "--scheme", "kalman"], "scheme 'kalman' unknown"),
    (["{P}", "--to", "tcp:127.0.0.1:5760"], "--to 'tcp:127.0.0.1:5760': expected"),
    (["{P}", "--to", "udpout:127.0.0.1:0"], "port must be"),
    (["{P}", "--to", "udpout:127.0.0.1"], "expected udpout:HOST:PORT"),
    (["{P}", "--speed", "fast"], "--speed 'fast'"),
    (["{P}", "--speed", "0"], "--speed '0'"),
    (["{P}", "--duration-s", "-5"], "--duration-s"),
    (["{P}", "--rate", "NOPE=3"], "unknown message 'NOPE'"),
    (["{P}", "--rate", "ATTITUDE=-1"], "HZ >= 0"),
    (["{P}", "--signing-key-file", "/no/such/key"], "cannot read"),
    (["{P}", "--from", "{R}"], "not both"),
    (["--from", "/no/such/run"], "not a folder"),
])
def test_bad_input_exits_2_with_a_clear_message(argv, needle, capsys, run_dir):
    profile = str(Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml")
    argv = [a.replace("{P}", profile).replace("{R}", str(run_dir)) for a in argv]
    assert main(["stream", *argv, "--quiet"]) == 2
    assert needle in capsys.readouterr().err


def test_run_folder_missing_files_exits_2(run_dir, tmp_path, capsys):
    folder = tmp_path / "partial"
    shutil.copytree(run_dir, folder)
    (folder / "nav.parquet").unlink()
    assert main(["stream", "--from", str(folder), "--quiet"]) == 2
    assert "missing nav.parquet" in capsys.readouterr().err


def test_non_loopback_destination_needs_bind(capsys, run_dir):
    # nothing is sent: the check happens before the socket exists
    assert main(["stream", "--from", str(run_dir), "--to", "udpout:192.0.2.1:14550"]) == 2
    assert "--bind" in capsys.readouterr().err


def test_tlog_onto_an_existing_file_exits_2_unless_force_or_append(run_dir, tmp_path, capsys):
    """Issue 15: the check happens before anything is flown or sent (exit 2 naming the
    file); --force replaces the file, --append adds to it, both together is bad input."""
    from test_telemetry_tlog import frames, write

    old = write(tmp_path / "old.tlog", frames(2))
    precious = old.read_bytes()
    port = str(free_udp_port())
    base = ["stream", "--from", str(run_dir), "--to", f"udpout:127.0.0.1:{port}", "--speed",
            "max", "--duration-s", "2", "--quiet", "--tlog", str(old)]
    assert main(base) == 2
    err = capsys.readouterr().err
    assert str(old) in err and "--force" in err and "--append" in err
    assert old.read_bytes() == precious
    assert main(base + ["--force", "--append"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(base + ["--append"]) == 0
    assert old.read_bytes().startswith(precious)
    # (the boot HEARTBEATs go out at 1 Hz of wall time while the folder loads: how many
    # depends on the machine's load, so the two streams are compared without them)
    n_appended = _played(read_tlog(old)) - 2
    assert n_appended > 0
    assert main(base + ["--force"]) == 0
    assert not old.read_bytes().startswith(precious)
    assert _played(read_tlog(old)) == n_appended  # the same 2 s stream, alone in the file


def _played(msgs) -> int:
    """Frames that are not boot HEARTBEATs (system_status MAV_STATE_BOOT)."""
    return sum(not (m.get_type() == "HEARTBEAT" and m.system_status == 1) for m in msgs)
