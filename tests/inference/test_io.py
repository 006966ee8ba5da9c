"""Tests of inference/io.py: measurement-file readers and writers (issue 4, data/README.md).

Error messages must name the file, the 1-based line (metadata lines counted) and the column.  The
point-cloud projection is checked against an oracle: points built by offsetting known points of the
standard profile along its normal (normal from a 4th-order finite difference of the profile, not from
the derivatives the projection uses) must come back with their tooth, flank, phi and deviation.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from topomod import files
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topomod.inference import io
from topomod.inference.io import DataError, LostMotionData, ProfileData, read_data, write_lost_motion_csv, write_profile_csv
from topomod.model.errors import ModelInputError
from topomod.model.params import Gear
from topomod.model.profile import standard_profile

#: The seed gear of SPEC section 0 (z_p = 40, r_p = 114.5, r_rp = 5, a = 2.2, b = 10 mm).
SEED = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
ARCSEC = math.pi / 648000.0
DATA_DIR = Path(__file__).resolve().parents[2] / "data"

META = ["# instrument: Klingelnberg P26", "# probe radius: 1.5 mm", "# a comment line without a colon"]
HEADER_LINE = len(META) + 1  # the header of the files below; data rows start on the next line


def trace_rows(n=12):
    phi = np.linspace(0.0, math.pi, n)
    return [[str(1 + j % 39), "right" if j % 2 else "left", repr(float(phi[j])), f"{(-1) ** j * 1.5 * j:.3f}"]
            for j in range(n)]


def lost_rows(n=12):
    torque = np.linspace(-30.0, 30.0, n)
    return [[f"{t:.6g}", f"{20.0 * t:.4f}", "loading" if j < n // 2 else "unloading"] for j, t in enumerate(torque)]


def write(tmp_path, header, rows, name="x.csv", meta=META):
    path = tmp_path / name
    path.write_text("\n".join([*meta, ",".join(header), *(",".join(r) for r in rows)]) + "\n", encoding="utf-8")
    return path


TRACE = ["tooth", "flank", "phi_rad", "deviation_um"]
LOST = ["torque_Nm", "angle_arcsec", "branch"]


def expect_error(path, line, column, pattern, **kwargs):
    """read_data(path) raises one DataError line naming file, line and (if given) column."""
    with pytest.raises(DataError) as info:
        read_data(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}:{line}:"), message
    if column is not None:
        assert f"column {column}:" in message, message
    assert re.search(pattern, message), message
    return message


# -- reading valid files -------------------------------------------------------------------------------
def test_trace_is_read_in_internal_units(tmp_path):
    rows = trace_rows()
    data = read_data(write(tmp_path, TRACE, rows), gear=SEED)
    assert isinstance(data, ProfileData) and data.source == "trace"
    np.testing.assert_array_equal(data.tooth, [int(r[0]) for r in rows])
    np.testing.assert_array_equal(data.flank, [1 if r[1] == "right" else -1 for r in rows])
    assert data.flank.dtype == np.int8
    np.testing.assert_array_equal(data.phi, [float(r[2]) for r in rows])
    np.testing.assert_allclose(data.deviation, [float(r[3]) * 1e-3 for r in rows], rtol=1e-15)  # um -> mm
    assert data.path == tmp_path / "x.csv"


def test_lost_motion_is_read_in_internal_units(tmp_path):
    rows = lost_rows()
    data = read_data(write(tmp_path, LOST, rows))
    assert isinstance(data, LostMotionData)
    np.testing.assert_allclose(data.torque, [float(r[0]) * 1e3 for r in rows], rtol=1e-15)  # N*m -> N*mm
    np.testing.assert_allclose(data.angle, [float(r[1]) * ARCSEC for r in rows], rtol=1e-15)  # arcsec -> rad
    np.testing.assert_array_equal(data.branch, [1] * 6 + [-1] * 6)


def test_branch_is_optional(tmp_path):
    data = read_data(write(tmp_path, LOST[:2], [r[:2] for r in lost_rows()]))
    np.testing.assert_array_equal(data.branch, np.zeros(12, np.int8))


def test_metadata_comments_blank_lines_and_whitespace(tmp_path):
    meta = ["#instrument:CMM: Zeiss Prismo ", "#   probe radius :  1.5 mm", "# just a comment", "", "# units: um"]
    rows = [[f" {c} " for c in r] for r in trace_rows()]
    path = write(tmp_path, [f" {h}" for h in TRACE], rows[:6] + [[""]] + rows[6:], meta=meta)
    path.write_text(path.read_text() + "\n\n# trailing: yes\n")
    data = read_data(path, gear=SEED)
    assert data.metadata == {"instrument": "CMM: Zeiss Prismo", "probe radius": "1.5 mm", "units": "um",
                             "trailing": "yes"}
    assert all(isinstance(v, str) for v in data.metadata.values())
    assert data.tooth.size == 12


def test_crlf_and_bom(tmp_path):
    path = write(tmp_path, TRACE, trace_rows())
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", b"\r\n"))
    data = read_data(path, gear=SEED)
    assert data.metadata["instrument"] == "Klingelnberg P26" and data.tooth.size == 12


def test_kind_is_detected_and_confirmed(tmp_path):
    trace = write(tmp_path, TRACE, trace_rows(), name="t.csv")
    lost = write(tmp_path, LOST, lost_rows(), name="l.csv")
    assert isinstance(read_data(trace, gear=SEED, kind="profile"), ProfileData)
    assert isinstance(read_data(lost, kind="lost-motion"), LostMotionData)
    message = expect_error(trace, HEADER_LINE, None, "profile.*kind='lost-motion'", gear=SEED, kind="lost-motion")
    assert "trace" in message
    expect_error(lost, HEADER_LINE, None, "lost-motion.*kind='profile'", kind="profile")
    with pytest.raises(ModelInputError, match="kind = 'trace' is not known; allowed: 'profile', 'lost-motion'"):
        read_data(trace, gear=SEED, kind="trace")


# -- errors ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("column, value, pattern", [
    ("deviation_um", "abc", "'abc' is not a number"),
    ("deviation_um", "", "'' is not a number"),
    ("deviation_um", "nan", "'nan' is not finite.*NaN policy"),
    ("phi_rad", "inf", "'inf' is not finite"),
    ("phi_rad", "-1e-9", "outside \\[0, pi\\]"),
    ("phi_rad", "3.1415926536", "outside \\[0, pi\\]"),
    ("flank", "up", "'up' is not known; allowed: 'right', 'left'"),
    ("tooth", "0", "'0' is not a tooth number.*1 ... z_c = 39"),
    ("tooth", "40", "'40' is not a tooth number"),
    ("tooth", "3.5", "'3.5' is not a tooth number"),
    ("tooth", "x", "'x' is not a tooth number"),
])
def test_bad_trace_value(tmp_path, column, value, pattern):
    rows = trace_rows()
    rows[9][TRACE.index(column)] = value
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 10, column, pattern, gear=SEED)


def test_brief_example_message(tmp_path):
    rows = trace_rows()
    rows[9][3] = "abc"
    expected = f"{tmp_path / 'x.csv'}:14: column deviation_um: 'abc' is not a number"
    with pytest.raises(DataError, match=re.escape(expected)):
        read_data(write(tmp_path, TRACE, rows), gear=SEED)


@pytest.mark.parametrize("column, value, pattern", [
    ("torque_Nm", "1,5", "extra field"),  # the comma splits the field: a ragged row
    ("torque_Nm", "NaN", "'NaN' is not finite"),
    ("angle_arcsec", "-inf", "'-inf' is not finite"),
    ("angle_arcsec", "12'", "is not a number"),
    ("branch", "down", "'down' is not known; allowed: 'loading', 'unloading'"),
])
def test_bad_lost_motion_value(tmp_path, column, value, pattern):
    rows = lost_rows()
    rows[4][LOST.index(column)] = value
    column = "branch" if pattern == "extra field" else column  # the extra field follows the last column
    expect_error(write(tmp_path, LOST, rows), HEADER_LINE + 5, column, pattern)


def test_ragged_rows(tmp_path):
    rows = trace_rows()
    rows[2] = rows[2][:2]
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 3, "phi_rad", "missing value.*2 fields.*4", gear=SEED)
    rows = trace_rows()
    rows[5].append("7")
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 6, "deviation_um", "extra field.*5 fields", gear=SEED)


def test_header_errors(tmp_path):
    rows = trace_rows()
    expect_error(write(tmp_path, TRACE[:3] + ["phi_rad"], rows), HEADER_LINE, "phi_rad",
                 "header names this column twice")
    expect_error(write(tmp_path, TRACE + ["temperature"], [r + ["20"] for r in rows]), HEADER_LINE, "temperature",
                 "unknown in a trace file; allowed columns: tooth, flank, phi_rad, deviation_um", gear=SEED)
    expect_error(write(tmp_path, TRACE[:3], [r[:3] for r in rows]), HEADER_LINE, "deviation_um",
                 "missing from the header of a trace file; required: tooth, flank, phi_rad, deviation_um", gear=SEED)
    expect_error(write(tmp_path, ["a", "b"], [["1", "2"]] * 12), HEADER_LINE, "a",
                 "no known column.*trace: tooth.*points: x_mm, y_mm.*lost-motion: torque_Nm")
    expect_error(write(tmp_path, ["angle_arcsec"], [["1"]] * 12), HEADER_LINE, "torque_Nm", "required: torque_Nm")


def test_empty_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    expect_error(empty, 1, None, "empty file: no header")
    only_meta = tmp_path / "meta.csv"
    only_meta.write_text("# instrument: x\n# date: 2024-05-01\n\n")
    expect_error(only_meta, 3, None, "empty file: no header")
    header_only = write(tmp_path, TRACE, [])
    expect_error(header_only, HEADER_LINE, None, "0 data rows; at least 10", gear=SEED)


def test_too_few_points(tmp_path):
    expect_error(write(tmp_path, TRACE, trace_rows(9)), HEADER_LINE + 9, None, "9 data rows; at least 10", gear=SEED)
    expect_error(write(tmp_path, LOST, lost_rows(9)), HEADER_LINE + 9, None, "9 data rows; at least 10")
    assert read_data(write(tmp_path, TRACE, trace_rows(10)), gear=SEED).tooth.size == 10


@pytest.mark.parametrize("sign, missing", [(1, "negative"), (-1, "positive")])
def test_lost_motion_needs_both_torque_signs(tmp_path, sign, missing):
    rows = [[f"{sign * (j + 1)}", f"{j}"] for j in range(12)]
    rows[3][0] = "0"  # zero torque counts for neither sign
    expect_error(write(tmp_path, LOST[:2], rows), HEADER_LINE + 12, "torque_Nm", f"no {missing} torque")


def test_profile_files_need_one_gear(tmp_path):
    path = write(tmp_path, TRACE, trace_rows())
    expect_error(path, HEADER_LINE, None, "needs gear=Gear")
    batch = Gear(pins=40, teeth=39, pin_circle_radius=[114.5, 114.6], pin_radius=5.0, eccentricity=2.2, face_width=10.0)
    expect_error(path, HEADER_LINE, None, "one design", gear=batch)
    points = write(tmp_path, ["x_mm", "y_mm"], [["0", "107.3"]] * 12, name="p.csv")
    expect_error(points, HEADER_LINE, None, "needs gear=Gear")


def test_duplicated_metadata_key(tmp_path):
    path = write(tmp_path, TRACE, trace_rows(), meta=["# date: 1", "# other", "# date : 2"])
    expect_error(path, 3, None, "metadata key 'date' is given twice", gear=SEED)


def test_not_utf8(tmp_path):
    """Read line by line, the first line that is not UTF-8 is named with its absolute byte offset."""
    path = tmp_path / "bin.csv"
    path.write_bytes(b"tooth,flank,phi_rad,deviation_um\n1,right,0.5,1.0\n1,left,0.5,\xff\xfe\n")
    with pytest.raises(DataError, match=re.escape(f"{path}: not UTF-8 text (invalid start byte at byte 60, line 3)")):
        read_data(path, gear=SEED)


def test_point_far_from_profile_is_refused(tmp_path):
    x, y = standard_profile(SEED, np.linspace(0.1, 3.0, 12))
    rows = [[repr(float(a)), repr(float(b))] for a, b in zip(x, y)]
    rows[7] = [repr(float(x[7] * 1.02)), repr(float(y[7] * 1.02))]  # about 2 mm outside
    expect_error(write(tmp_path, ["x_mm", "y_mm"], rows), HEADER_LINE + 8, "x_mm, y_mm",
                 "mm from the standard profile \\(limit 1.0 mm\\); check the gear and the frame", gear=SEED)


# -- point-cloud projection: oracle ------------------------------------------------------------------------
def outward_normal(gear, t, h=1e-3):
    """Unit outward normal of the standard profile from a 4th-order central difference of the points."""
    p = lambda s: np.array(standard_profile(gear, s))
    dx, dy = (-p(t + 2 * h) + 8 * p(t + h) - 8 * p(t - h) + p(t - 2 * h)) / (12 * h)
    norm = np.hypot(dx, dy)
    return dy / norm, -dx / norm  # t runs counterclockwise seen from +z, so outward is to its right


def oracle_points(gear, rng, teeth):
    tooth = np.repeat(teeth, 16)
    flank = np.tile([1, -1], tooth.size // 2)
    phi = rng.uniform(1e-3, math.pi - 1e-3, tooth.size)
    phi[:4] = [1e-3, math.pi - 1e-3, 1e-3, math.pi - 1e-3]  # next to the root and the tip on both flanks
    deviation = rng.uniform(-0.05, 0.05, tooth.size)
    deviation[4:6] = [0.05, -0.05]
    t = 2 * math.pi * (tooth - 1) + np.where(flank > 0, phi, 2 * math.pi - phi)
    x, y = standard_profile(gear, t)
    nx, ny = outward_normal(gear, t)
    assert np.all(nx * x + ny * y > 0)  # the normal points out of the disc (which is star-shaped about O_c)
    return tooth, flank, phi, deviation, x + deviation * nx, y + deviation * ny


@pytest.mark.parametrize("gear", [
    SEED,
    Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0,
         k1_definition="a*zc/rp"),
    Gear(pins=12, teeth=11, pin_circle_radius=40.0, pin_radius=3.0, eccentricity=2.5, face_width=8.0),
], ids=["seed", "seed-E1", "z12"])
def test_projection_oracle(gear, tmp_path):
    rng = np.random.default_rng(4)
    teeth = sorted({1, 2, gear.teeth // 2, gear.teeth - 1, gear.teeth})
    tooth, flank, phi, deviation, x, y = oracle_points(gear, rng, teeth)
    got_tooth, got_flank, got_phi, got_dev, converged = io.project_points(gear, x, y)
    assert converged.all()
    np.testing.assert_array_equal(got_tooth, tooth)
    np.testing.assert_array_equal(got_flank, flank)
    np.testing.assert_allclose(got_phi, phi, rtol=0, atol=1e-9)  # brief: 1e-9 rad
    np.testing.assert_allclose(got_dev, deviation, rtol=0, atol=1e-9)  # brief: 1e-9 mm
    # the same through a file, with 17 significant digits
    path = write(tmp_path, ["x_mm", "y_mm"], [[repr(float(a)), repr(float(b))] for a, b in zip(x, y)])
    data = read_data(path, gear=gear, kind="profile")
    assert data.source == "points" and data.metadata["probe radius"] == "1.5 mm"
    np.testing.assert_array_equal(data.tooth, tooth)
    np.testing.assert_array_equal(data.flank, flank)
    np.testing.assert_allclose(data.phi, phi, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data.deviation, deviation, rtol=0, atol=1e-9)


def test_projection_sign_root_and_tip():
    """Independent of the normal: a point radially outside the root or the tip is excess material (+)."""
    t = np.array([0.0, math.pi, 2 * math.pi * 5, 2 * math.pi * 5 + math.pi])
    x, y = standard_profile(SEED, t)
    scale = 1 + np.array([1e-4, 1e-4, -1e-4, -1e-4])
    tooth, flank, phi, deviation, converged = io.project_points(SEED, x * scale, y * scale)
    assert converged.all()
    np.testing.assert_allclose(deviation, np.hypot(x, y) * (scale - 1), rtol=1e-6)
    np.testing.assert_allclose(phi, [0, math.pi, 0, math.pi], atol=1e-9)
    assert tooth[1] == 1 and tooth[3] == 6  # a root is shared by two teeth: its tooth number is not tested


def test_projection_written_back_as_trace(tmp_path):
    tooth, flank, phi, deviation, x, y = oracle_points(SEED, np.random.default_rng(1), [3, 30])
    points = write(tmp_path, ["x_mm", "y_mm"], [[repr(float(a)), repr(float(b))] for a, b in zip(x, y)])
    data = read_data(points, gear=SEED)
    back = read_data(write_profile_csv(tmp_path / "trace.csv", data), gear=SEED)
    assert back.source == "trace" and back.metadata == data.metadata
    np.testing.assert_allclose(back.deviation, deviation, rtol=0, atol=2e-9)


# -- writers and round trips -------------------------------------------------------------------------------
keys = st.text(alphabet="abcdefxyz _-.#0123456789", min_size=1, max_size=12).filter(lambda k: k == k.strip())
values = st.text(alphabet=st.characters(blacklist_characters="\r\n", blacklist_categories=("Cs",)), max_size=20)
metadata = st.dictionaries(keys, values, max_size=4)


@st.composite
def profiles(draw):
    n = draw(st.integers(10, 40))
    # a point is measured once: (tooth, flank, phi) unique (the reader refuses a duplicated row)
    keys = draw(st.lists(st.tuples(st.integers(1, 39), st.sampled_from([-1, 1]), st.floats(0.0, math.pi)),
                         min_size=n, max_size=n, unique=True))
    tooth, flank, phi = (list(column) for column in zip(*keys))
    dev = draw(st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n))  # up to the bound, 1 mm
    return ProfileData(tooth=tooth, flank=flank, phi=phi, deviation=dev, metadata=draw(metadata))


@st.composite
def lost_motions(draw):
    n = draw(st.integers(10, 40))
    size = st.floats(1e-3, 1e7)
    torque = [draw(size), -draw(size)] + draw(st.lists(st.just(0.0) | size | size.map(lambda v: -v),
                                                       min_size=n - 2, max_size=n - 2))
    angle = draw(st.lists(st.floats(-0.0174, 0.0174), min_size=n, max_size=n))  # within 1 degree
    branch = draw(st.one_of(st.just([0] * n), st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n)))
    return LostMotionData(torque=torque, angle=angle, branch=branch, metadata=draw(metadata))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=profiles())
def test_profile_round_trip(tmp_path, data):
    path = write_profile_csv(tmp_path / "p.csv", data)
    back = read_data(path, gear=SEED)
    np.testing.assert_array_equal(back.tooth, data.tooth)
    np.testing.assert_array_equal(back.flank, data.flank)
    np.testing.assert_array_equal(back.phi, data.phi)  # written with repr: exact
    np.testing.assert_allclose(back.deviation, data.deviation, rtol=0, atol=5.001e-10)  # 6 decimals of um
    assert back.metadata == {k: v.strip() for k, v in data.metadata.items()}
    again = read_data(write_profile_csv(tmp_path / "p2.csv", back), gear=SEED)  # a second trip is exact
    np.testing.assert_array_equal(again.deviation, back.deviation)
    assert (tmp_path / "p2.csv").read_text() == path.read_text()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=lost_motions())
def test_lost_motion_round_trip(tmp_path, data):
    path = write_lost_motion_csv(tmp_path / "l.csv", data)
    back = read_data(path, kind="lost-motion")
    np.testing.assert_allclose(back.torque, data.torque, rtol=5.001e-6, atol=0)  # 6 significant digits
    np.testing.assert_allclose(back.angle, data.angle, rtol=0, atol=0.5001e-4 * ARCSEC)  # 4 decimals of arcsec
    np.testing.assert_array_equal(back.branch, data.branch)
    assert back.metadata == {k: v.strip() for k, v in data.metadata.items()}
    # split on newlines only: str.splitlines also breaks at control characters such as \x1e in metadata
    assert ("branch" in path.read_text().split("\n")[len(data.metadata)]) == bool(np.all(data.branch != 0))


def test_writer_formats_and_metadata_argument(tmp_path):
    data = ProfileData(tooth=[1] * 10, flank=[1, -1] * 5, phi=[0.5] * 10, deviation=[-0.0123456789] * 10,
                       metadata={"ignored": "yes"})
    text = write_profile_csv(tmp_path / "p.csv", data, {"instrument": "P26", "probe radius": 1.5}).read_text()
    assert text.splitlines()[:4] == ["# instrument: P26", "# probe radius: 1.5", "tooth,flank,phi_rad,deviation_um",
                                     "1,right,0.5,-12.345679"]
    lost = LostMotionData(torque=[1234.56789, -1.0] * 5, angle=[ARCSEC * 12.345678] * 10, branch=[0] * 10)
    lines = write_lost_motion_csv(tmp_path / "l.csv", lost, {}).read_text().splitlines()
    assert lines[:3] == ["torque_Nm,angle_arcsec", "1.23457,12.3457", "-0.001,12.3457"]


def test_writer_is_atomic(tmp_path, monkeypatch):
    data = ProfileData(tooth=[1] * 10, flank=[1] * 10, phi=[0.5] * 10, deviation=[0.0] * 10)
    target = tmp_path / "p.csv"
    target.write_text("old")

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", fail)  # the one atomic writer, topomod.files
    with pytest.raises(OSError, match="disk full"):
        write_profile_csv(target, data)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]
    monkeypatch.undo()
    write_profile_csv(target, data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"] and target.stat().st_mode & 0o777 == files.file_mode()


@pytest.mark.parametrize("meta", [{"a:b": "1"}, {"": "1"}, {" a": "1"}, {"a": "two\nlines"}, {"a\rb": "1"}])
def test_writer_refuses_bad_metadata(tmp_path, meta):
    data = ProfileData(tooth=[1] * 10, flank=[1] * 10, phi=[0.5] * 10, deviation=[0.0] * 10)
    with pytest.raises(ModelInputError, match="metadata key"):
        write_profile_csv(tmp_path / "p.csv", data, meta)
    assert not any(tmp_path.iterdir())


def test_writer_refuses_partial_branch(tmp_path):
    lost = LostMotionData(torque=[1.0, -1.0] * 5, angle=[0.0] * 10, branch=[1] * 9 + [0])
    with pytest.raises(ModelInputError, match="every row or on none"):
        write_lost_motion_csv(tmp_path / "l.csv", lost)


@pytest.mark.parametrize("fields, pattern", [
    (dict(flank=[0] * 10), "flank \\+1 or -1"),
    (dict(phi=[4.0] * 10), "phi in \\[0, pi\\]"),
    (dict(deviation=[math.nan] * 10), "finite deviation"),
    (dict(tooth=[1] * 9), "1-D of one length"),
    (dict(source="cmm"), "source 'trace' or 'points'"),
])
def test_profile_data_validates(fields, pattern):
    base = dict(tooth=[1] * 10, flank=[1] * 10, phi=[0.5] * 10, deviation=[0.0] * 10)
    with pytest.raises(ModelInputError, match=pattern):
        ProfileData(**{**base, **fields})


def test_profile_data_refuses_fractional_tooth_numbers():
    with pytest.raises(TypeError, match="same_kind"):  # numpy's casting error: no silent truncation
        ProfileData(tooth=[1.5] * 10, flank=[1] * 10, phi=[0.5] * 10, deviation=[0.0] * 10)


def test_lost_motion_data_validates():
    with pytest.raises(ModelInputError, match="finite torque"):
        LostMotionData(torque=[math.inf] * 10, angle=[0.0] * 10, branch=[0] * 10)
    with pytest.raises(ModelInputError, match="branch"):
        LostMotionData(torque=[1.0] * 10, angle=[0.0] * 10, branch=[2] * 10)


def test_schema_lists_every_column():
    """data/schema.md documents exactly the columns of io.LAYOUTS, with their unit, required or optional."""
    text = (DATA_DIR / "schema.md").read_text(encoding="utf-8")
    documented = {}
    for line in text.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0] in io.LAYOUTS:
            documented[(cells[0], cells[1])] = (cells[2], cells[3])
    expected = {(layout, col): (unit, "optional" if col in io.OPTIONAL else "required")
                for layout, cols in io.LAYOUTS.items() for col, unit in cols.items()}
    assert documented == expected


# -- limits, physical bounds, duplicates, streaming ---------------------------------------------------------
def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = write(tmp_path, TRACE, trace_rows())
    size = path.stat().st_size
    monkeypatch.setattr(io, "MAX_FILE_BYTES", size - 1)
    with pytest.raises(DataError) as info:
        read_data(path, gear=SEED)
    assert str(info.value).startswith(f"{path}: {size} bytes; a measurement file may hold at most {size - 1} bytes")
    monkeypatch.setattr(io, "MAX_FILE_BYTES", size)
    assert read_data(path, gear=SEED).tooth.size == 12


def test_the_shipped_limits_are_the_documented_ones():
    """data/README.md states the limits; a change of a constant must change the documentation too."""
    text = (DATA_DIR / "README.md").read_text(encoding="utf-8")
    assert (io.MAX_ROWS, io.MAX_FILE_BYTES, io.MAX_POINT_DEVIATION, io.MAX_LOST_MOTION_ANGLE) == \
        (1_000_000, 200_000_000, 1.0, 3600.0)
    for fragment in ("1 000 000 data rows", "200 MB", "1000 µm", "3600 arcsec", "65 536 bytes", "1000 metadata"):
        assert fragment in text, fragment


def test_a_file_over_the_row_limit_is_refused_at_the_first_row_too_many(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "MAX_ROWS", 11)
    expect_error(write(tmp_path, TRACE, trace_rows(12)), HEADER_LINE + 12, None, "more than 11 data rows", gear=SEED)
    assert read_data(write(tmp_path, TRACE, trace_rows(11)), gear=SEED).tooth.size == 11


def test_a_line_over_the_length_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "MAX_LINE_BYTES", 200)
    path = write(tmp_path, TRACE, trace_rows(), meta=[*META, "# note: " + "x" * 300])
    expect_error(path, len(META) + 1, None, "longer than 200 bytes", gear=SEED)


@pytest.mark.parametrize("value, ok", [("1000", True), ("-1000", True), ("1000.001", False), ("-2.5e3", False)])
def test_a_deviation_beyond_1_mm_is_physically_impossible(tmp_path, value, ok):
    rows = trace_rows()
    rows[6][3] = value
    path = write(tmp_path, TRACE, rows)
    if ok:
        assert read_data(path, gear=SEED).deviation[6] == pytest.approx(float(value) * 1e-3)
    else:
        expect_error(path, HEADER_LINE + 7, "deviation_um", f"'{value}' is beyond the physical bound "
                     r"\|deviation\| <= 1000 um", gear=SEED)


@pytest.mark.parametrize("value, ok", [("3600", True), ("-3600", True), ("3600.5", False), ("1e5", False)])
def test_a_lost_motion_angle_beyond_1_degree_is_physically_impossible(tmp_path, value, ok):
    rows = lost_rows()
    rows[3][1] = value
    path = write(tmp_path, LOST, rows)
    if ok:
        assert read_data(path).angle[3] == pytest.approx(float(value) * ARCSEC)
    else:
        expect_error(path, HEADER_LINE + 4, "angle_arcsec", r"beyond the physical bound \|angle\| <= 3600 arcsec")


def test_a_duplicated_trace_row_names_both_lines(tmp_path):
    rows = trace_rows(14)
    rows[11] = [rows[4][0], rows[4][1], rows[4][2], "0.25"]  # same tooth, flank and phi, another deviation
    rows[12] = list(rows[2])  # a second, later repeat: the first in file order is named
    rows[12][1] = rows[12][1].upper()  # 'RIGHT' is 'right'
    message = expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 12, None, "duplicate of line", gear=SEED)
    assert f"duplicate of line {HEADER_LINE + 5}: tooth {rows[4][0]}, flank {rows[4][1]}, phi_rad {rows[4][2]}" \
        in message


def test_a_duplicated_point_is_refused_and_a_repeated_lost_motion_reading_is_not(tmp_path):
    x, y = standard_profile(SEED, np.linspace(0.1, 3.0, 12))
    rows = [[repr(float(a)), repr(float(b))] for a, b in zip(x, y)]
    rows[9] = rows[3]
    expect_error(write(tmp_path, ["x_mm", "y_mm"], rows), HEADER_LINE + 10, None, f"duplicate of line "
                 f"{HEADER_LINE + 4}: point", gear=SEED)
    rows = lost_rows()
    rows[7] = rows[6]  # a test may read the same torque and angle twice in a row
    assert read_data(write(tmp_path, LOST, rows)).torque.size == 12


def test_chunks_do_not_change_what_is_read_or_which_error_comes_first(tmp_path, monkeypatch):
    """Rows are converted CHUNK_ROWS at a time: with chunks of 4 rows the data are the same, and of two bad
    fields the first in file order is named, also across chunks and before a later ragged row."""
    path = write(tmp_path, TRACE, trace_rows(23))
    whole = read_data(path, gear=SEED)
    monkeypatch.setattr(io, "CHUNK_ROWS", 4)
    chunked = read_data(path, gear=SEED)
    for name in ("tooth", "flank", "phi", "deviation"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))
    rows = trace_rows(23)
    rows[9][3], rows[9][0] = "abc", "99"  # one row, two bad fields: the first column checked (tooth) is named
    rows[17][2] = "7"
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 10, "tooth", "'99' is not a tooth number", gear=SEED)
    rows = trace_rows(23)
    rows[10][2] = "-1"
    rows[11] = rows[11][:2]  # ragged, in the same chunk as the bad phi above it
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 11, "phi_rad", "outside", gear=SEED)
    rows[10][2] = "0.5"
    expect_error(write(tmp_path, TRACE, rows), HEADER_LINE + 12, "phi_rad", "missing value", gear=SEED)


def test_the_record_holds_the_sha256_of_the_bytes_read(tmp_path):
    import hashlib

    path = write(tmp_path, TRACE, trace_rows())
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", b"\r\n"))
    assert read_data(path, gear=SEED).sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def _peak_bytes(path, n) -> int:
    import gc
    import tracemalloc

    gc.collect()
    tracemalloc.start()
    try:
        data = read_data(path, gear=SEED)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert data.tooth.size == n
    return peak


def _trace_file(path, n, comment=None):
    rows = [f"{1 + j % 39},{'right' if (j // 39) % 2 else 'left'},{(j // 78 + 0.5) * math.pi / 1000!r},"
            f"{math.sin(j) * 20:.6f}" for j in range(n)]
    path.write_text("\n".join([",".join(TRACE), *(rows if comment is None else (f"{r}\n{comment}" for r in rows))])
                    + "\n")
    return path


def test_memory_grows_with_the_rows_kept_not_with_the_file(tmp_path):
    """Peak memory of reading trace rows (tracemalloc): each further row costs below 100 bytes (the arrays kept
    take 25, plus its line number and one copy; the former reader of the whole text took ~480 a row), above a
    fixed cost of one chunk of text (CHUNK_ROWS rows); the same rows with a 200-byte comment after each (5 times
    the bytes) need no more than 10 % extra."""
    n = 10000
    one = _peak_bytes(_trace_file(tmp_path / "one.csv", n), n)
    two = _peak_bytes(_trace_file(tmp_path / "two.csv", 2 * n), 2 * n)
    padded = _trace_file(tmp_path / "padded.csv", n, comment="# " + "c" * 198)
    assert padded.stat().st_size > 5 * (tmp_path / "one.csv").stat().st_size
    assert (two - one) / n < 100, (one, two)
    assert _peak_bytes(padded, n) < 1.1 * one, one
