"""Bad input: exit code 2, a message naming the file and what is missing, and no run folder
(nor a temporary one) left behind."""
from __future__ import annotations

import pytest
from importer_data import WALK, need

from harness.cli import main


def _refused(args, out, capsys, *needles):
    assert main(["process", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for n in needles:
        assert n in err, (n, err)
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def _walk_copy(tmp_path, imu_lines=None, ubx_bytes=None):
    d = tmp_path / "walk"
    d.mkdir()
    data = need(WALK / "imu_1730.csv").read_bytes()
    if imu_lines is not None:
        data = b"\n".join(data.split(b"\n")[:imu_lines])
    (d / "imu_1730.csv").write_bytes(data)
    (d / "imu_1730.csv.tag").write_bytes((WALK / "imu_1730.csv.tag").read_bytes())
    ubx = (WALK / "gnss_1730.ubx").read_bytes()
    (d / "gnss_1730.ubx").write_bytes(ubx if ubx_bytes is None else ubx[:ubx_bytes])
    return d


@pytest.mark.parametrize("cut, needles", [
    ({"imu_lines": 6}, ("imu_1730.csv", "fewer than 10 complete")),
    # shorter than one NAV-PVT frame (100 bytes)
    ({"ubx_bytes": 60}, ("gnss_1730.ubx", "NAV-PVT")),
], ids=["truncated_imu_csv", "truncated_ubx_stream"])
def test_truncated_logger_folder(tmp_path, capsys, cut, needles):
    d = _walk_copy(tmp_path, **cut)
    _refused([str(d)], tmp_path / "run", capsys, *needles)


_RATES = ("t_s,w_ib_b_x_rad_s,w_ib_b_y_rad_s,w_ib_b_z_rad_s,f_ib_b_x_m_s2,f_ib_b_y_m_s2,"
          "f_ib_b_z_m_s2")
_UNITLESS = "t_s,accel_x,accel_y,accel_z,gyro_x,gyro_y,gyro_z"
_INCREMENTS_NO_DVZ = "t_s,dtheta_b_x_rad,dtheta_b_y_rad,dtheta_b_z_rad,dv_b_x_m_s,dv_b_y_m_s"
_FIXES = "t_s,lat_deg,lon_deg,alt_m"


def _rows(fmt: str, n: int) -> str:
    return "".join(fmt.format(k * 0.01) + "\n" for k in range(n))


#: (imu.csv, gnss.csv, extra arguments, what the message must name), one contract folder each
CONTRACT_CASES = {
    "csv_with_a_missing_column": (
        _INCREMENTS_NO_DVZ + "\n" + _rows("{},0,0,0,0,0", 100),
        _FIXES + "\n0,47,8,500\n1,47,8,500\n", ["--format", "csv"], ("imu.csv", "dv_b_z")),
    "gnss_csv_without_position": (
        _UNITLESS + "\n" + _rows("{},0,0,-1,0,0,0", 100),
        "t_s,lat_deg,alt_m\n0,47,500\n", [], ("gnss.csv", "lon_<deg|rad>")),
    # |f| = 0.3: neither 1 g nor 9.8 m/s^2
    "implausible_accelerometer_unit": (
        _UNITLESS + "\n" + _rows("{},0,0,-0.3,0,0,0", 100),
        _FIXES + "\n0,47,8,500\n", [], ("imu.csv", "specific force")),
    # declared m/s^2 but 1.3 g at rest (a mis-scaled export): refused by the still check
    "stationary_specific_force_far_from_g": (
        _RATES + "\n" + _rows("{},0,0,0,0,0,-12.75", 1000),
        _FIXES + "\n" + "".join(f"{k},47,8,500\n" for k in range(10)), [],
        ("stationary |specific force| = 12.750",)),
    "fixes_without_sigmas_for_the_loose_filter": (
        _RATES + "\n" + _rows("{},0,0,0,0,0,-9.80", 1000),
        "t_s,lat_deg,lon_deg,alt_m,vn_m_s,ve_m_s,vd_m_s\n"
        + "".join(f"{k},47,8,500,0,0,0\n" for k in range(10)), ["--scheme", "loose"],
        ("sigma_n_m", "no accuracy")),
    "tight_without_raw_observables": (
        _RATES + "\n" + _rows("{},0,0,0,0,0,-9.80", 1000),
        _FIXES + "\n" + "".join(f"{k},47,8,500\n" for k in range(10)), ["--scheme", "tight"],
        ("no raw GNSS",)),
    "spp_fixes_without_raw_observables": (
        _RATES + "\n" + _rows("{},0,0,0,0,0,-9.80", 1000),
        _FIXES + "\n" + "".join(f"{k},47,8,500\n" for k in range(10)), ["--fixes", "spp"],
        ("--fixes spp", "no raw GNSS")),
}


@pytest.mark.parametrize("case", list(CONTRACT_CASES))
def test_contract_folder_refused(tmp_path, capsys, case):
    imu, gnss, extra, needles = CONTRACT_CASES[case]
    d = tmp_path / "c"
    d.mkdir()
    (d / "imu.csv").write_text(imu)
    (d / "gnss.csv").write_text(gnss)
    _refused([str(d), *extra], tmp_path / "run", capsys, *needles)


def test_pos_reference_without_overlap(tmp_path, capsys):
    need(WALK)
    text = (WALK / "gnss_1730_sf.pos").read_text().replace("2025/08/28", "2025/08/29")
    ref = tmp_path / "late.pos"
    ref.write_text(text)
    _refused([str(WALK), "--reference", str(ref)], tmp_path / "run", capsys, str(ref),
             "no epoch inside the log's time span")


def test_unknown_vehicle_file(tmp_path, capsys):
    need(WALK)
    _refused([str(WALK), "--vehicle", str(tmp_path / "nope.toml")], tmp_path / "run", capsys,
             "nope.toml")
