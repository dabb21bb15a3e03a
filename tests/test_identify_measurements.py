"""Reading and validating SPEC's measurement CSV."""

import warnings

import numpy as np
import pytest

import model
from identify.measurements import (MeasurementWarning, check_measurements, measurements_to_csv,
                                   parse_measurements, read_measurements)
from model.errors import DataFileError, UserError
from test_identify_support import simulate_measurements

HEADER = "config,q1,q2,q3,q4,q5,q6,point,x,y,z,station"
Q_A = "10,-60,40,5,30,0"
Q_B = "-20,-80,90,15,-40,20"


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _file(tmp_path, text, name="meas.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_stations_missing_points_and_repeated_configs(tmp_path, kr270):
    text = "\n".join([
        "# a comment line", HEADER,
        f"a,{Q_A},1,1000.5,2000,1500,T1",
        f"a,{Q_A},3,1010,2100,1400,T1",
        "",
        f"a,{Q_A},2,1020,2050,1450,T2",
        f"b,{Q_B},2,-500,1900,1200,T2",
        f"a-again,{Q_A},1,1000.4,2000.1,1500,T1",
    ]) + "\n"
    path = _file(tmp_path, text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeasurementWarning)  # made-up coordinates
        m = read_measurements(path, kr270)
    assert m.config_ids == ("a", "b", "a-again")
    assert m.station_ids == ("T1", "T2")
    assert m.has_station_column
    np.testing.assert_array_equal(m.config, [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(m.point, [1, 3, 2, 2, 1])
    np.testing.assert_array_equal(m.station, [0, 0, 1, 1, 0])
    np.testing.assert_allclose(m.q[0], [10, -60, 40, 5, 30, 0])
    np.testing.assert_allclose(m.q[2], m.q[0])
    np.testing.assert_allclose(m.xyz[0], [1000.5, 2000, 1500])
    assert m.source == str(path)


def test_without_station_column_everything_is_station_S1(tmp_path, kr270):
    text = "config,q1,q2,q3,q4,q5,q6,point,x,y,z\n" + f"1,{Q_A},1,1,2,3\n" + f"1,{Q_A},2,4,5,6\n"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeasurementWarning)
        m = read_measurements(_file(tmp_path, text), kr270)
    assert m.station_ids == ("S1",) and not m.has_station_column


def test_round_trip_through_csv_keeps_every_value(tmp_path, kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(1), n_configs=6, n_stations=2, missing=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # plausible data: no warning at all
        back = read_measurements(_file(tmp_path, measurements_to_csv(m)), kr270)
    np.testing.assert_array_equal(back.q, m.q)
    np.testing.assert_allclose(back.xyz, m.xyz, atol=1e-6)
    np.testing.assert_array_equal(back.point, m.point)
    assert [back.station_ids[s] for s in back.station] == [m.station_ids[s] for s in m.station]
    assert [back.config_ids[c] for c in back.config] == [m.config_ids[c] for c in m.config]


@pytest.mark.parametrize("row, line, message", [
    (f"a,{Q_A},1,nan,2,3,S1", 3, r"x is 'nan'.*finite"),
    (f"a,{Q_A},1,1,inf,3,S1", 3, r"y is 'inf'.*finite"),
    ("a,10,-60,abc,5,30,0,1,1,2,3,S1", 3, r"q3 'abc' is not a number"),
    (f"a,{Q_A},1,1,2,,S1", 3, r"z '' is not a number"),
    (f"a,{Q_A},4,1,2,3,S1", 3, r"unknown point index 4.*3 tool point"),
    (f"a,{Q_A},0,1,2,3,S1", 3, r"unknown point index 0"),
    (f"a,{Q_A},one,1,2,3,S1", 3, r"point 'one' is not a point index"),
    (f"a,{Q_B},3,1,2,3,S1", 3, r"config 'a' has q1 = -20.0 here but 10.0 on line 2.*same joint values"),
    (f"a,{Q_A},1,1,2,3,S1", 3, r"point 1 of config 'a' \(station S1\) is measured twice \(also on line 2\)"),
    (f"a,{Q_A},1,1,2,S1", 3, r"expected 12 cells"),
    (f",{Q_A},1,1,2,3,S1", 3, r"empty config id"),
    (f"a,{Q_A},2,1,2,3,", 3, r"empty station id"),
])
def test_bad_rows_name_file_and_line(tmp_path, kr270, row, line, message):
    text = HEADER + "\n" + f"a,{Q_A},1,1000,2000,1500,S1\n" + row + "\n"
    path = _file(tmp_path, text)
    with pytest.raises(DataFileError, match=rf"^{path}:{line}: {message}"):
        read_measurements(path, kr270)


@pytest.mark.parametrize("header, message", [
    ("config,q1,q2,q3,q4,q5,q6,point,x,y", r"missing column\(s\) z"),
    ("config,q1,q2,q3,q4,q5,point,x,y,z", r"missing column\(s\) q6.*6 joints"),
    ("config,q1,q2,q3,q4,q5,q6,q7,point,x,y,z", r"unexpected column\(s\) q7"),
    ("config,q1,q2,q3,q4,q5,q6,point,x,y,z,x", r"column 'x' appears twice"),
])
def test_bad_headers_name_the_columns(tmp_path, kr270, header, message):
    path = _file(tmp_path, "# comment\n" + header + "\n")
    with pytest.raises(DataFileError, match=rf"^{path}:2: {message}"):
        read_measurements(path, kr270)


def test_empty_missing_and_header_only_files(tmp_path, kr270):
    with pytest.raises(DataFileError, match=r"no such measurement file"):
        read_measurements(tmp_path / "absent.csv", kr270)
    path = _file(tmp_path, "# nothing\n\n")
    with pytest.raises(DataFileError, match=rf"^{path}: no header and no data"):
        read_measurements(path, kr270)
    path = _file(tmp_path, HEADER + "\n")
    with pytest.raises(DataFileError, match=rf"^{path}: the file has a header but no measurement rows"):
        read_measurements(path, kr270)


def test_joints_outside_limits_warn_with_line(tmp_path, kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(0), n_configs=4)
    q = m.q.copy()
    q[0, 1] = -150.0  # q2 limits [-145, 0]
    path = _file(tmp_path, measurements_to_csv(type(m)(m.config_ids, q, m.station_ids, m.config, m.point,
                                                       m.station, m.xyz)))
    with pytest.warns(MeasurementWarning, match=rf"^{path}:2: config '{m.config_ids[0]}' has q2 = -150 outside "
                                                rf"its limits \[-145, 0\]"):
        read_measurements(path, kr270)


def test_radian_joints_are_an_error_unless_the_angle_unit_says_so(tmp_path, kr270):
    from model.units import InputUnits

    m, _ = simulate_measurements(kr270, np.random.default_rng(2), n_configs=5)
    radians = type(m)(m.config_ids, np.radians(m.q), m.station_ids, m.config, m.point, m.station, m.xyz)
    path = _file(tmp_path, measurements_to_csv(radians))
    with pytest.raises(UserError, match=r"look like radians; give --angle-unit rad"):
        read_measurements(path, kr270)
    converted = read_measurements(path, kr270, units=InputUnits(angle="rad"))
    np.testing.assert_allclose(converted.q, m.q, rtol=1e-12)
    # An explicit --angle-unit deg turns the check off (small angles can be legitimate).
    np.testing.assert_allclose(read_measurements(path, kr270, units=InputUnits(angle="deg")).q, radians.q)


def test_metre_coordinates_are_an_error_naming_length_unit_m(tmp_path, kr270):
    from model.units import InputUnits

    m, _ = simulate_measurements(kr270, np.random.default_rng(3), n_configs=5)
    metres = type(m)(m.config_ids, m.q, m.station_ids, m.config, m.point, m.station, m.xyz / 1000.0)
    path = _file(tmp_path, measurements_to_csv(metres))
    with pytest.raises(UserError, match=r"look like metres, give --length-unit m"):
        read_measurements(path, kr270)
    converted = read_measurements(path, kr270, units=InputUnits(length="m"))
    np.testing.assert_allclose(converted.xyz, m.xyz, atol=1e-3)  # the CSV's 6 decimals of a metre


def test_in_memory_measurements_are_checked_against_the_robot(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(4), n_configs=3)
    planar = model.load_robot("planar2r")
    with pytest.raises(UserError, match=r"robot planar2r has 2 joints"):
        check_measurements(m, planar)
    bad = type(m)(m.config_ids, m.q, m.station_ids, m.config, m.point + 1, m.station, m.xyz)
    with pytest.raises(UserError, match=r"point indices must lie in 1..3"):
        check_measurements(bad, kr270)
    xyz = m.xyz.copy()
    xyz[0, 0] = np.nan
    with pytest.raises(UserError, match=r"NaN"):
        check_measurements(type(m)(m.config_ids, m.q, m.station_ids, m.config, m.point, m.station, xyz), kr270)


def test_parse_measurements_from_text_names_its_source(kr270):
    with pytest.raises(DataFileError, match=r"^memo.csv:2: unknown point index 9"):
        parse_measurements(HEADER + "\n" + f"a,{Q_A},9,1,2,3,S1\n", kr270, source="memo.csv")
