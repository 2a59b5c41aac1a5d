"""Body files and de Leva (1996) bodies: checks with their messages, composition by hand numbers."""

import json

import pytest

from somersault_physics import interface
from somersault_physics.anthropometry import (ANKLE_ON_FOOT, RADIUS_COLUMN, REFERENCE_STATURE, body_from_table,
                                              read_segment_table)
from somersault_physics.body import REQUIRED, SEGMENTS, Body, BodyError, load_body, save_body

from harness.paths import BODIES, DEFAULT_BODY, SEGMENT_TABLE


@pytest.fixture(scope="module")
def table():
    return read_segment_table(SEGMENT_TABLE)


@pytest.fixture()
def default_data():
    return json.loads(DEFAULT_BODY.read_text())


# --- bad bodies: each case and its message -------------------------------------------------------

def drop(path):
    def edit(d):
        *parents, last = path
        for key in parents:
            d = d[key]
        del d[last]
    return edit


def put(path, value):
    def edit(d):
        *parents, last = path
        for key in parents:
            d = d[key]
        d[last] = value
    return edit


BAD_BODIES = [
    ("missing segment", drop(("segments", "head")), r"missing segment\(s\) head"),
    ("missing field", drop(("segments", "thigh", "length")), r"segment 'thigh' has no 'length' \[m\]"),
    ("missing trunk field", drop(("segments", "trunk", "shoulder")), r"segment 'trunk' has no 'shoulder' \[m\]"),
    ("zero mass", put(("segments", "shank", "mass"), 0), r"shank\.mass = 0 must be positive and finite \[kg\]"),
    ("negative inertia", put(("segments", "head", "inertia"), -0.03),
     r"head\.inertia = -0\.03 must be positive and finite \[kg\.m2\]"),
    ("negative length", put(("segments", "upper_arm", "length"), -0.3),
     r"upper_arm\.length = -0\.3 must be positive and finite \[m\]"),
    ("NaN", put(("segments", "foot", "com"), float("nan")), r"foot\.com = nan must be positive and finite \[m\]"),
    ("infinite", put(("segments", "thigh", "mass"), float("inf")), r"thigh\.mass = inf must be positive and finite"),
    ("text value", put(("segments", "forearm", "mass"), "3.3"), r"forearm\.mass = '3\.3' must be a number \[kg\]"),
    ("boolean value", put(("segments", "forearm", "com"), True), r"forearm\.com = True must be a number \[m\]"),
    ("com beyond the distal joint", put(("segments", "thigh", "com"), 0.5),
     r"thigh\.com = 0\.5 m must be less than thigh\.length = 0\.431658 m"),
    ("trunk com beyond the neck", put(("segments", "trunk", "com"), 0.7),
     r"trunk\.com = 0\.7 m must be less than trunk\.neck = 0\.616814 m"),
    ("foot com beyond the toe", put(("segments", "foot", "com"), 0.3),
     r"foot\.com = 0\.3 m must be less than foot\.length = 0\.213744 m"),
    ("shoulder beyond the neck", put(("segments", "trunk", "shoulder"), 0.65),
     r"trunk\.shoulder = 0\.65 m must not exceed trunk\.neck = 0\.616814 m"),
    ("unknown field", put(("segments", "foot", "width"), 0.1),
     r"segment 'foot' has unknown field 'width'; allowed: mass, inertia, com, length"),
    ("unknown segment", put(("segments", "tail"), {"mass": 1.0}), r"unknown segment\(s\) tail"),
    ("no segments", drop(("segments",)), r"a body file is an object with 'name' and 'segments'"),
    ("segments not an object", put(("segments",), [1, 2]), r"'segments' must be an object"),
]


@pytest.mark.parametrize("case, edit, message", BAD_BODIES, ids=[c[0] for c in BAD_BODIES])
def test_bad_body_file_gives_its_message(tmp_path, default_data, case, edit, message):
    edit(default_data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(default_data))       # json writes NaN / Infinity, which json reads back
    with pytest.raises(BodyError, match=message) as info:
        load_body(path)
    assert str(path) in str(info.value)              # the message names the file


def test_bad_json_and_missing_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"name": "x", "segments": {')
    with pytest.raises(BodyError, match=f"{path}: not valid JSON"):
        load_body(path)
    with pytest.raises(BodyError, match="no such body file"):
        load_body(tmp_path / "absent.json")


def test_body_errors_are_value_errors():
    assert issubclass(BodyError, ValueError)


# --- good bodies ----------------------------------------------------------------------------------

def test_shipped_bodies_load_and_round_trip(tmp_path):
    paths = sorted(BODIES.glob("*.json"))
    assert len(paths) >= 2                           # the default and at least one more
    for path in paths:
        body = load_body(path)
        out = tmp_path / path.name
        save_body(body, out)
        assert load_body(out) == body
        assert Body.from_parameters(body.to_parameters()).to_parameters() == body.to_parameters()
    assert not list(tmp_path.glob("*.tmp"))         # atomic write leaves no temporary file


def test_de_leva_masses_sum_to_body_mass(table):
    for sex in ("male", "female"):
        for mass, stature in ((75.0, 1.78), (60.0, 1.65), (90.0, 1.90)):
            body = body_from_table(table, mass, stature, sex)
            # de Leva's fractions sum to 1 within their 4 digits; values are rounded to 6 digits.
            assert body.total_mass == pytest.approx(mass, rel=2e-4), (sex, mass)


def test_table_rows_hold_de_levas_numbers(table):
    # de Leva (1996) Table 4, male: forearm EJC-WJC and hand WJC-MET3 (the numbers used by hand below).
    assert table[("EJC-WJC", "male")] == dict(L_mm=268.9, mass=0.0162, com=0.4574, r_sag=0.276, r_trans=0.265,
                                               r_long=0.121)
    assert table[("WJC-MET3", "male")] == dict(L_mm=86.2, mass=0.0061, com=0.7900, r_sag=0.628, r_trans=0.513,
                                                r_long=0.401)
    assert table[("CERV-MIDH", "male")]["r_trans"] == 0.306 and table[("CERV-MIDH", "male")]["r_sag"] == 0.328
    assert REFERENCE_STATURE["male"] == 1.741


def test_forearm_with_hand_by_parallel_axis(table):
    body = body_from_table(table, 75.0, 1.78, "male")
    k = 1.78 / 1.741                                  # stature over de Leva's male reference stature
    Lf, Lh = 0.2689 * k, 0.0862 * k                   # forearm and hand lengths [m]
    mf, mh = 2 * 0.0162 * 75.0, 2 * 0.0061 * 75.0     # both arms: 2.43 kg and 0.915 kg
    cf, ch = 0.4574 * Lf, Lf + 0.7900 * Lh            # centres from the elbow [m]
    Jf, Jh = mf * (0.265 * Lf) ** 2, mh * (0.513 * Lh) ** 2   # r_trans: about the medio-lateral axis
    m = mf + mh
    c = (mf * cf + mh * ch) / m
    J = Jf + mf * (cf - c) ** 2 + Jh + mh * (ch - c) ** 2
    fa = body.segments["forearm"]
    # body_from_table rounds to 6 significant digits: 1e-5 relative.
    assert fa["mass"] == pytest.approx(m, rel=1e-5) and m == pytest.approx(3.345, rel=1e-12)
    assert fa["com"] == pytest.approx(c, rel=1e-5)
    assert fa["inertia"] == pytest.approx(J, rel=1e-5)
    assert fa["length"] == pytest.approx(Lf, rel=1e-5)


def test_trunk_head_and_foot_composition(table):
    body = body_from_table(table, 75.0, 1.78, "male")
    k = 1.78 / 1.741
    s = body.segments
    Lt = 0.6033 * k                                   # CERV-MIDH: hip to neck joint
    assert s["trunk"]["neck"] == pytest.approx(Lt, rel=1e-5)
    assert s["trunk"]["shoulder"] == pytest.approx(0.5155 * k, rel=1e-5)      # MIDS-MIDH
    assert s["trunk"]["com"] == pytest.approx((1 - 0.5138) * Lt, rel=1e-5)    # de Leva measures from CERV
    # Radius of gyration about the somersault (medio-lateral) axis: the 'transverse' column, 0.306.
    assert RADIUS_COLUMN == "r_trans"
    assert s["trunk"]["inertia"] == pytest.approx(0.4346 * 75 * (0.306 * Lt) ** 2, rel=1e-5)
    Lhd = 0.2429 * k                                  # VERT-CERV, measured from the neck joint
    assert s["head"]["com"] == pytest.approx((1 - 0.5002) * Lhd, rel=1e-5)
    assert s["head"]["inertia"] == pytest.approx(0.0694 * 75 * (0.315 * Lhd) ** 2, rel=1e-5)
    Lft = 0.2581 * k                                  # HEEL-TTIP; the ankle 0.19 of it from the heel
    assert ANKLE_ON_FOOT == 0.19
    assert s["foot"]["com"] == pytest.approx((0.4415 - 0.19) * Lft, rel=1e-5)
    assert s["foot"]["length"] == pytest.approx((1 - 0.19) * Lft, rel=1e-5)
    assert s["thigh"]["mass"] == pytest.approx(2 * 0.1416 * 75, rel=1e-5)     # both legs


def test_default_body_file_is_the_de_leva_default(table, default_data):
    made = body_from_table(table, 75.0, 1.78, "male")
    assert set(default_data["segments"]) == set(made.segments)
    for s in SEGMENTS:
        assert default_data["segments"][s] == pytest.approx(made.segments[s], rel=1e-12), s


def test_interface_default_body_is_the_default_file(default_data):
    # The FMU parameters carry the dynamic fields only (drawing lengths are not FMU parameters).
    for s in SEGMENTS:
        for k in REQUIRED[s]:
            assert interface.DEFAULT_BODY[s][k] == default_data["segments"][s][k], (s, k)


@pytest.mark.parametrize("args, message", [
    ((75.0, 1.78, "other"), "sex = 'other' must be 'male' or 'female'"),
    ((10.0, 1.78, "male"), "body mass = 10.0 kg is outside 20-250 kg"),
    ((75.0, 3.0, "female"), "stature = 3.0 m is outside 1.0-2.5 m"),
])
def test_body_from_table_bad_arguments(table, args, message):
    with pytest.raises(ValueError, match=message):
        body_from_table(table, *args)


def test_segment_table_bad_row(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("# comment\nsegment,endpoints,sex,L_mm,mass,com,r_sag,r_trans,r_long\n"
                    "head,VERT-CERV,male,242.9,0.0694,half,0.303,0.315,0.261\n")
    with pytest.raises(ValueError, match=f"{path}: data row 1"):
        read_segment_table(path)
