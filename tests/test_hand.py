import math

import pytest

from gripstate.hand import ROBOTIQ_3F, Finger, Hand, HandError, Joint


def test_robotiq_constants_follow_the_reference():
    assert ROBOTIQ_3F.finger_names == ("A", "B", "C")
    a = ROBOTIQ_3F.finger("A")
    lims = [(math.degrees(j.lower_rad), math.degrees(j.upper_rad)) for j in a.joints]
    assert [x for lim in lims for x in lim] == pytest.approx([0, 70, 0, 90, -55, 43])
    assert (ROBOTIQ_3F.motor_open, ROBOTIQ_3F.motor_closed) == (6, 240)
    assert ROBOTIQ_3F.g_columns == ["g_A", "g_B", "g_C"]
    assert ROBOTIQ_3F.c_columns_of("B") == ["c_B1", "c_B2", "c_B3"]
    assert len(ROBOTIQ_3F.q_columns) == 9


def test_round_trip_through_dict():
    assert Hand.from_dict(ROBOTIQ_3F.to_dict()) == ROBOTIQ_3F


def test_another_hand_gets_its_own_columns():
    two = Hand(
        name="two-finger",
        fingers=tuple(
            Finger(n, (Joint("1", 0, 1, 0.05), Joint("2", 0, 1.2, 0.04)), ("p", "d"))
            for n in ("L", "R")
        ),
    )
    assert two.c_columns == ["c_Lp", "c_Ld", "c_Rp", "c_Rd"]
    assert (two.n_fingers, two.n_joints, two.n_sensors) == (2, 2, 2)


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: Joint("1", 1.0, 0.5, 0.05), "must be below"),
        (lambda: Joint("", 0, 1, 0.05), "non-empty"),
        (lambda: Joint("1", 0, 1, 0.0), "link_length_m"),
        (lambda: Finger("A", (), ("1",)), "at least one joint"),
        (lambda: Finger("A", (Joint("1", 0, 1, 1), Joint("1", 0, 1, 1)), ()), "duplicate joint"),
        (lambda: Hand("h", ()), "at least one finger"),
        (lambda: Hand("h", ROBOTIQ_3F.fingers, motor_open=200, motor_closed=100), "motor_open"),
    ],
)
def test_inconsistent_descriptions_are_refused(build, message):
    with pytest.raises(HandError, match=message):
        build()


def test_from_dict_names_the_missing_field():
    d = ROBOTIQ_3F.to_dict()
    del d["fingers"][0]["joints"][1]["upper_rad"]
    with pytest.raises(HandError, match="meta.json.*upper_rad"):
        Hand.from_dict(d, source="meta.json")


def test_unknown_finger_is_named():
    with pytest.raises(HandError, match="unknown finger 'D'"):
        ROBOTIQ_3F.finger("D")


def test_config_from_dict_names_the_source_and_unknown_fields():
    from dataclasses import dataclass

    from gripstate.config import config_from_dict

    @dataclass
    class Cfg:
        rate_hz: float = 50.0

        def __post_init__(self):
            if self.rate_hz <= 0:
                raise ValueError("Cfg.rate_hz: expected a positive number")

    assert config_from_dict(Cfg, {"rate_hz": 30.0}, "cfg.json") == Cfg(30.0)
    with pytest.raises(ValueError, match=r"cfg.json: unknown fields \['rat_hz'\]"):
        config_from_dict(Cfg, {"rat_hz": 30.0}, "cfg.json")
    with pytest.raises(ValueError, match=r"^cfg.json: Cfg.rate_hz: expected a positive"):
        config_from_dict(Cfg, {"rate_hz": -1.0}, "cfg.json")
    with pytest.raises(ValueError, match="cfg.json: expected a JSON object"):
        config_from_dict(Cfg, [1], "cfg.json")
