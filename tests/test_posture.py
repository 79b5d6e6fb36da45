"""The posture measures on bodies posed by hand: balance, the free arm, tiptoes, effort, REBA."""

import math

import numpy as np
import pytest
import torch

from flexgrasp.geometry.rotations import axis_rotation
from flexgrasp.posture import (
    PostureModel,
    aggregate_posture,
    free_knee_flexion_deg,
    posture_measures,
    reba_lower_arm_score,
    reba_neck_score,
    reba_score,
    reba_trunk_score,
    reba_upper_arm_score,
    support_margin_m,
)


def _pose(body, **deg):
    """A body pose from {bone: (x, y, z) degrees} (anny's local-bone axis-angle)."""
    pose = torch.zeros(1, body.num_body_joints, 3)
    for bone, xyz in deg.items():
        pose[0, body.body_joint_names.index(bone.replace("_", "."))] = torch.tensor(
            [math.radians(a) for a in xyz]
        )
    return pose


def _standing(body, pose, tilt_deg: float = 0.0):
    """Posed vertices and joints (1, ., 3), tilted about x, lowest vertex on the floor."""
    R = axis_rotation(torch.tensor([math.radians(tilt_deg)]), 0)
    with torch.no_grad():
        out = body(pose, global_orient=R)
    v, j = out.vertices.numpy().astype(np.float64), out.joints.numpy().astype(np.float64)
    lift = -v[..., 2].min()
    return v + [0, 0, lift], j + [0, 0, lift]


ARMS_DOWN = {"upperarm01_R": (0, 0, 45), "upperarm01_L": (0, 0, -45)}


@pytest.fixture(scope="module")
def model(anny_body):
    return PostureModel.for_body(anny_body)


def test_the_body_model_gives_mass_and_reach(model):
    assert 45 < model.mass_kg < 90  # the mean adult, 1.69 m
    assert 1.8 < model.flat_reach_m < 2.2


def test_standing_is_balanced_and_tipped_is_not(anny_body, model):
    pose = _pose(anny_body, **ARMS_DOWN)
    upright = posture_measures(*_standing(anny_body, pose), model, 1.0)[0]
    tipped = posture_measures(*_standing(anny_body, pose, 20.0), model, 1.0)[0]
    assert upright["balanced"] and upright["balance_margin_cm"] > 2
    assert not tipped["balanced"] and tipped["balance_margin_cm"] < -10
    assert upright["lean_deg"] < 5 and tipped["lean_deg"] > 15
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1.0]])
    assert support_margin_m(square, np.array([0.5, 0.5, 1.0])) == pytest.approx(0.5)
    assert support_margin_m(square, np.array([1.5, 0.5, 1.0])) == pytest.approx(-0.5)


def test_a_raised_free_arm_is_flagged(anny_body, model):
    down = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    up = _pose(anny_body, upperarm01_R=(0, 0, 45), upperarm01_L=(150, 0, 0))
    raised = posture_measures(*_standing(anny_body, up), model, 1.0)[0]
    assert not down["free_arm_raised"] and down["plausible"]
    assert raised["free_arm_raised"] and not raised["plausible"]


def test_tiptoes_count_only_within_flat_footed_reach(anny_body, model):
    toes = _pose(anny_body, **ARMS_DOWN, foot_L=(40, 0, 0), foot_R=(40, 0, 0))
    flat = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    low = posture_measures(*_standing(anny_body, toes), model, 1.0)[0]
    high = posture_measures(*_standing(anny_body, toes), model, model.flat_reach_m + 0.1)[0]
    assert not flat["on_toes"]
    assert low["on_toes"] and low["needless_toes"] and not low["plausible"]
    assert high["on_toes"] and not high["needless_toes"]


def test_a_crouch_counts_only_where_the_object_is_high_enough_to_stand(anny_body, model):
    # a squat: thighs raised 90 deg, knees bent 110 deg, the trunk upright
    squat = _pose(
        anny_body,
        **ARMS_DOWN,
        upperleg01_L=(-90, 0, 0),
        upperleg01_R=(-90, 0, 0),
        lowerleg01_L=(110, 0, 0),
        lowerleg01_R=(110, 0, 0),
    )
    stand = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 0.75)[0]
    at_table = posture_measures(*_standing(anny_body, squat), model, 0.75)[0]
    on_floor = posture_measures(*_standing(anny_body, squat), model, 0.15)[0]
    assert stand["knee_flexion_deg"] < 10 and not stand["needless_crouch"]
    assert at_table["knee_flexion_deg"] > 90
    assert at_table["needless_crouch"] and not at_table["plausible"]
    assert not on_floor["needless_crouch"]  # 0.15 m is below the straight-legged stoop reach
    assert 0.4 < model.stoop_reach_m < 0.8
    assert free_knee_flexion_deg(0.75, 0.6) == 30
    assert free_knee_flexion_deg(0.4, 0.6) == pytest.approx(90)


def test_a_free_arm_held_out_sideways_is_flagged(anny_body, model):
    down = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    out = _pose(anny_body, upperarm01_R=(0, 0, 45), upperarm01_L=(0, 0, 30))  # left arm out
    sideways = posture_measures(*_standing(anny_body, out), model, 1.0)[0]
    assert not down["free_arm_out"]
    assert sideways["free_arm_out"] and not sideways["free_arm_raised"]
    assert not sideways["plausible"]


def test_a_free_hand_held_up_on_a_bent_elbow_is_flagged_unless_it_rests(anny_body, model):
    down = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    # the upper arm hanging, the elbow bent 90 deg: the forearm held out in front at the waist
    held = _standing(anny_body, _pose(anny_body, **ARMS_DOWN, lowerarm01_L=(90, 0, 0)))
    # the forearm folded across the belly, the hand lying on it
    folded = _standing(anny_body, _pose(anny_body, **ARMS_DOWN, lowerarm01_L=(0, 0, -110)))
    up = posture_measures(*held, model, 1.0)[0]
    assert down["free_hand_elevation_deg"] < 30 and not down["free_arm_lifted"]
    assert up["free_hand_elevation_deg"] > 55 and up["free_arm_lifted"]
    assert not up["free_arm_out"] and not up["free_arm_raised"]  # the upper arm hangs
    assert not up["plausible"]
    on_belly = posture_measures(*folded, model, 1.0)[0]
    assert on_belly["free_hand_elevation_deg"] > 45 and not on_belly["free_arm_lifted"]
    # the same hand held out, but resting on the furniture (1 cm from it)
    braced = posture_measures(*held, model, 1.0, free_hand_furniture_m=np.array([0.01]))[0]
    assert not braced["free_arm_lifted"] and braced["plausible"]
    two_hands = posture_measures(*held, model, 1.0, free_arm=False)[0]
    assert not two_hands["free_arm_lifted"]


def test_a_straddle_is_a_wide_stance(anny_body, model):
    stand = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    # both legs spread 30 deg out to the side
    spread = _pose(anny_body, **ARMS_DOWN, upperleg01_L=(0, 0, -30), upperleg01_R=(0, 0, 30))
    wide = posture_measures(*_standing(anny_body, spread), model, 1.0)[0]
    assert 0.18 < model.hip_width_m < 0.28
    assert stand["feet_apart_cm"] < 100 * 2.0 * model.hip_width_m and not stand["wide_stance"]
    assert wide["feet_apart_cm"] > 100 * 2.5 * model.hip_width_m
    assert wide["wide_stance"] and not wide["plausible"]


def test_reba_of_standing_and_of_a_deep_stoop(anny_body, model):
    # by hand: trunk 1, neck 1, legs 1 -> A 1; upper arm 1, lower arm 2 (straight), wrist 1
    # -> B 1; C(1, 1) = 1
    assert reba_score(1, 1, 1, 1, 2, 1) == 1
    stand = posture_measures(*_standing(anny_body, _pose(anny_body, **ARMS_DOWN)), model, 1.0)[0]
    assert stand["reba_parts"] == {
        "trunk": 1,
        "neck": 1,
        "legs": 1,
        "upper_arm": 1,
        "lower_arm": 2,
        "wrist": 1,
    }
    assert stand["reba"] == 1
    # a deep stoop: hips flexed 60 (the pelvis tipped forward by 60 so the legs stand) and the
    # spine 5 x 6 degrees, the arms hanging towards the floor
    stoop = _pose(
        anny_body,
        upperleg01_L=(-60, 0, 0),
        upperleg01_R=(-60, 0, 0),
        **{f"spine0{i}": (6, 0, 0) for i in range(1, 6)},
        upperarm01_R=(90, 0, 45),
        upperarm01_L=(90, 0, -45),
    )
    row = posture_measures(*_standing(anny_body, stoop, 60.0), model, 0.3)[0]  # legs upright
    parts = row["reba_parts"]
    assert parts["trunk"] == 4 and parts["legs"] == 1  # > 60 degrees of flexion
    assert parts["upper_arm"] >= 3  # the arms hang ~90 degrees from the trunk
    # by hand for those parts: Table A(neck 1, trunk 4, legs 1) = 3; Table B(lower arm 2,
    # upper arm 3 or 4, wrist 1) = 4 or 5; Table C(3, 4) = 3, C(3, 5) = 4
    expected = {(3, 2, 1): 3, (4, 2, 1): 4}
    key = (parts["upper_arm"], parts["lower_arm"], parts["wrist"])
    if parts["neck"] == 1 and key in expected:
        assert row["reba"] == expected[key]
    assert row["reba"] == reba_score(**parts)
    assert row["static_effort_nm"] > stand["static_effort_nm"] + 50
    assert abs(stand["static_effort_nm"]) < 30  # close to the rest pose's effort


def test_reba_part_scores_follow_the_published_ranges():
    assert [reba_trunk_score(a, False) for a in (0, 10, -10, 40, -30, 70)] == [1, 2, 2, 3, 3, 4]
    assert reba_trunk_score(10, True) == 3
    assert [reba_neck_score(a, False) for a in (10, 30, -15)] == [1, 2, 2]
    assert [reba_upper_arm_score(a, False) for a in (0, -30, 30, 60, 120)] == [1, 2, 2, 3, 4]
    assert reba_upper_arm_score(60, True) == 4
    assert [reba_lower_arm_score(a) for a in (80, 20, 130)] == [1, 2, 2]
    assert reba_score(5, 3, 4, 6, 2, 3) == 11  # the worst of tables A and B (9, 9): C = 11
    assert reba_score(5, 3, 4, 6, 2, 3, load=3, coupling=3) == 12


def test_aggregates_are_shares_of_the_kept_samples():
    rows = [
        {
            "plausible": True,
            "balanced": True,
            "free_arm_raised": False,
            "needless_toes": False,
            "needless_crouch": False,
            "free_arm_out": True,
            "free_arm_lifted": False,
            "wide_stance": False,
            "feet_apart_cm": 30.0,
            "knee_flexion_deg": 10.0,
            "lean_deg": 10.0,
            "static_effort_nm": 5.0,
            "reba": 3,
        },
        {
            "plausible": False,
            "balanced": False,
            "free_arm_raised": True,
            "needless_toes": True,
            "needless_crouch": True,
            "free_arm_out": True,
            "free_arm_lifted": True,
            "wide_stance": True,
            "feet_apart_cm": 70.0,
            "knee_flexion_deg": 90.0,
            "lean_deg": 30.0,
            "static_effort_nm": 15.0,
            "reba": 7,
        },
    ]
    agg = aggregate_posture(rows)
    assert agg["plausible_pct"] == 50 and agg["top1_plausible_pct"] == 100
    assert agg["free_arm_raised_pct"] == 50 and agg["reba_mean"] == 5 and agg["lean_deg"] == 20
    assert agg["needless_crouch_pct"] == 50 and agg["free_arm_out_pct"] == 100
    assert agg["knee_flexion_deg"] == 50 and agg["free_arm_lifted_pct"] == 50
    assert agg["wide_stance_pct"] == 50 and agg["feet_apart_cm"] == 50
    # rows of an older result, without the newer measures, leave them undefined
    old = aggregate_posture([{k: v for k, v in r.items() if k != "needless_crouch"} for r in rows])
    assert np.isnan(old["needless_crouch_pct"]) and old["plausible_pct"] == 50
