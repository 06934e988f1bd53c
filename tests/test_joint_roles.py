"""The Allegro joint-role table against the kinematics it describes, and the closing it drives."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexgrasp_system.hand import joint_roles
from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.sim.protocol import PROTOCOL_NAMES, load_protocol

TIPS = {"index": "link_3_tip", "middle": "link_7_tip", "ring": "link_11_tip", "thumb": "link_15_tip"}


def _tip_motion(joint: int, q0: np.ndarray, dq: float = 0.05) -> np.ndarray:
    """How the joint's finger tip moves in H (m per rad) from q0 (a finite difference of our FK)."""
    kin = allegro_kinematics()
    finger = joint_roles.JOINT_ROLES[joint][0]
    q = torch.as_tensor(np.stack([q0, q0 + dq * np.eye(16)[joint]]))
    X = kin.forward(q).numpy()
    k = kin.link_index[TIPS[finger]]
    return (X[1, k, :3, 3] - X[0, k, :3, 3]) / dq


def test_roles_describe_what_each_joint_does():
    q0 = np.zeros(16)
    q0[12] = 0.6  # the thumb swung out, as in the open hand
    curled = q0.copy()
    curled[list(joint_roles.joints("flexion"))] = 0.5
    for j, (finger, role) in joint_roles.JOINT_ROLES.items():
        v = _tip_motion(j, q0)
        if role == "flexion" and finger != "thumb":
            assert v[0] > 0.02, f"joint_{j}: flexion must curl the tip towards the palm normal (+x of H)"
        if role == "abduction":  # about the finger's base axis: it swings a curled finger sideways (y of H)
            assert np.linalg.norm(v) < 1e-6, f"joint_{j}: a straight finger turns about its own length"
            w = _tip_motion(j, curled)
            assert abs(w[1]) > 0.03 and abs(w[1]) > 3 * abs(w[0]), f"joint_{j}: sideways, got {w}"
        if role == "opposition":
            assert v[0] > 0.05, "joint_12 swings the thumb tip towards the palm"
        if role == "twist":
            assert np.linalg.norm(v) < 1e-6, "joint_13 rolls a straight thumb about its own length"
    bent = q0.copy()
    bent[14] = bent[15] = 0.8  # a bent thumb: its flexion joints now curl the tip, twist moves it too
    assert np.linalg.norm(_tip_motion(14, q0)) > 0.05 and np.linalg.norm(_tip_motion(13, bent)) > 0.02


def test_joint_selection_and_bad_names():
    assert joint_roles.joints("abduction") == (0, 4, 8)
    assert joint_roles.joints("flexion", "thumb") == (14, 15)
    assert joint_roles.joints(("flexion", "opposition"), "thumb") == (12, 14, 15)
    assert len(joint_roles.joints()) == 16
    with pytest.raises(ValueError, match="unknown joint role"):
        joint_roles.joints("curl")
    with pytest.raises(ValueError, match="unknown finger"):
        joint_roles.joints(finger="pinky")


@pytest.mark.parametrize("name", PROTOCOL_NAMES)
def test_protocols_squeeze_the_flexion_and_thumb_twist_joints(name):
    """The versioned protocols name their squeeze joints; in the roles' words, flexion + the thumb's twist."""
    assert tuple(sorted(load_protocol(name).squeeze_joints)) == joint_roles.joints(("flexion", "twist"))


@pytest.mark.parametrize("name", ["strict", "dexdiffuser"])
def test_protocols_read_the_hand_gains_the_station_uses(name):
    """The gains live once, in controllers/sim_gains.yaml; the protocols name that file instead of copying it.
    Independent reference: Drake's Allegro example (FACTS section 2), Kp 13.6, Kd 1.09, 1.6x on joint_12."""
    from dexgrasp_system.robot_models import load_gains

    p, table = load_protocol(name), load_gains()["allegro"]
    assert p.hand_kp == tuple(table[f"joint_{i}"][0] for i in range(16))
    assert p.hand_kd == tuple(table[f"joint_{i}"][1] for i in range(16))
    expected_kp = np.full(16, 13.6)
    expected_kp[12] *= 1.6
    np.testing.assert_allclose(p.hand_kp, expected_kp)
    np.testing.assert_allclose(p.hand_kd[12], 1.6 * 1.09)


def test_a_protocol_with_a_gains_file_without_the_hand_is_refused(tmp_path):
    text = (load_protocol.__globals__["PROTOCOL_DIR"] / "strict.yaml").read_text()
    gains = tmp_path / "gains.yaml"
    gains.write_text("panda:\n  kp: {panda_joint1: 1.0}\n  kd: {panda_joint1: 0.1}\n")
    bad = tmp_path / "p.yaml"
    bad.write_text(text.replace("hand_gains: controllers/sim_gains.yaml", f"hand_gains: {gains}"))
    with pytest.raises(ValueError, match="needs an allegro table"):
        load_protocol(bad)


def test_closing_targets_open_the_preshape_squeeze_the_goal_and_respect_limits():
    p = load_protocol("strict")
    lo, hi = (t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))
    q = (lo + hi) / 2
    start, goal = p.closing_targets(q)
    sq = np.array(p.squeeze_joints)
    other = np.setdiff1d(np.arange(16), sq)
    assert np.allclose(start[sq], q[sq] - p.preshape_open_rad) and np.allclose(goal[sq], q[sq] + p.squeeze_rad)
    assert np.array_equal(start[other], q[other]) and np.array_equal(goal[other], q[other])
    start, goal = p.closing_targets(hi)  # a grasp at the upper limits: the squeeze may not pass them
    assert np.all(goal <= hi) and np.allclose(goal, hi)
    start, _ = p.closing_targets(lo)
    assert np.all(start >= lo)
