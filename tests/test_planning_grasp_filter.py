"""The table filter and the IK ranking: known answers for hands above, in and approaching through the table."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Box, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import BodyIndex

from dexgrasp_system import robot_models
from dexgrasp_system.grasp.frames import rigid_transform_to_grasp
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.planning.grasp_filter import TableFilter, rank_for_ik
from dexgrasp_system.planning.ik_config import load_ik_config
from dexgrasp_system.sim.protocol import load_protocol

IK = load_ik_config()
Q_OPEN = np.asarray(IK.pregrasp_q_allegro)
TABLE = (0.0, 0.0, 1.0, 0.0)  # z = 0 in W
DOWN = RotationMatrix.MakeYRotation(np.pi / 2)  # +x of H (the approach) along -z of W; fingers along +x of W
UP = RotationMatrix.MakeYRotation(-np.pi / 2)  # approaching from below


def _filter(**kw):
    return TableFilter(TABLE, IK.pregrasp_retreat_m, load_protocol("strict").closing_targets, **kw)


def _grasp(R, p, q=Q_OPEN):
    return rigid_transform_to_grasp(RigidTransform(R, p), q)


def _reach_along_palm_normal(hand_plant, q) -> float:
    """Drake's answer: how far any collision primitive reaches along +x of H, for joint angles q."""
    _, plant, scene_graph, _ = hand_plant
    ctx = plant.CreateDefaultContext()
    qq = plant.GetPositions(ctx)
    qq[robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)] = q
    plant.SetPositions(ctx, qq)
    inspector = scene_graph.model_inspector()
    best = -np.inf
    for k in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(k))
        X_WB = plant.EvalBodyPoseInWorld(ctx, body)
        for gid in plant.GetCollisionGeometriesForBody(body):
            X_WG = X_WB.multiply(inspector.GetPoseInFrame(gid))
            shape = inspector.GetShape(gid)
            if isinstance(shape, Sphere):
                best = max(best, X_WG.translation()[0] + shape.radius())
            elif isinstance(shape, Box):
                half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
                corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * half
                best = max(best, X_WG.multiply(corners.T)[0].max())
    return best


def test_a_hand_high_above_the_table_is_kept_and_one_in_it_is_not(hand_plant):
    f = _filter(clearance_m=0.005)
    high, low = _grasp(DOWN, [0.5, 0.0, 0.5]), _grasp(DOWN, [0.5, 0.0, 0.02])
    check = f.check(np.stack([high, low]))
    assert list(check.keep) == [True, False]
    # Palm down, the lowest hand point is the one that reaches farthest along the palm normal: Drake's
    # collision geometry of the hand-only plant (W = H) at the closing target. The filter's surface
    # samples may fall short of that extreme by a few millimetres, never beyond it.
    q_goal = load_protocol("strict").closing_targets(Q_OPEN)[1]
    expected = 0.5 - _reach_along_palm_normal(hand_plant, q_goal)
    assert expected - 1e-9 <= check.min_height_m[0, 0] < expected + 0.01
    assert check.reasons(0.005)[1].endswith("at the grasp") and check.reasons(0.005)[0] == ""
    raised = f.check(_grasp(DOWN, [0.5, 0.0, 0.6])[None])  # raised 10 cm: every lowest point too
    assert np.allclose(raised.min_height_m - check.min_height_m[:1], 0.1)


def test_an_approach_from_below_is_caught_before_the_grasp():
    f = _filter(clearance_m=0.005)
    # H 6 cm up, approaching upwards: the grasp clears, the way in (from 8 cm further down) does not.
    check = f.check(_grasp(UP, [0.5, 0.0, 0.06])[None])
    assert not check.keep[0] and check.min_height_m[0, 2] < 0 < check.min_height_m[0, 0]
    assert "at the approach" in check.reasons(0.005)[0] or "at the pregrasp" in check.reasons(0.005)[0]


def test_the_filter_rejects_a_bad_plane():
    with pytest.raises(ValueError, match="unit normal pointing up"):
        TableFilter((0, 0, -1, 0), 0.08, load_protocol("strict").closing_targets)


def test_ranking_by_score_then_reachability():
    near = _grasp(DOWN, [0.5, 0.0, 0.25])
    far = _grasp(DOWN, [0.9, 0.4, 0.25])
    below = _grasp(UP, [0.5, 0.0, 0.25])
    g = np.stack([far, near, below])
    assert list(rank_for_ik(g, scores=[0.99, 0.98, 0.2])) == [1, 0, 2]  # a near tie: the nearer first
    assert list(rank_for_ik(g, scores=[0.99, 0.50, 0.80])) == [0, 2, 1]  # clear score differences decide
    assert list(rank_for_ik(g)) == [0, 1, 2]  # no scores: the planner's order
    assert list(rank_for_ik(g, scores=[0.9, 0.9, 0.9])) == [1, 2, 0]  # equal scores: from below costs 0.3 m
