"""GroundTruthJudge: held means lifted and near the hand, measured to the object's nearest surface point."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform

from dexgrasp_system.station.judges import GroundTruthJudge
from dexgrasp_system.station.pick_and_rotate import load_trial_config
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.sim_station import make_sim_station, object_points_M


@pytest.fixture(scope="module")
def tall_box_station():
    sc = load_scenario()
    sc.object.size = [0.06, 0.06, 0.30]  # a 30 cm tall box: its centre is 15 cm from either end
    return make_sim_station(sc), sc


def _poses(station, X_WM, p_WH):
    """Body poses with the object at X_WM and hand_root at p_WH (the rest at the identity)."""
    plant = station.plant
    poses = [RigidTransform() for _ in range(plant.num_bodies())]
    body = plant.GetBodyByName("box", station.object_instance)
    poses[int(body.index())] = X_WM
    hand = plant.GetFrameByName("hand_root")
    poses[int(hand.body().index())] = RigidTransform(p_WH).multiply(hand.GetFixedPoseInBodyFrame().inverse())
    return poses


def test_station_object_points_are_the_box_corners(tall_box_station):
    station, sc = tall_box_station
    p = station.object_points_M
    assert p.shape == (8, 3) and np.allclose(np.abs(p), [0.03, 0.03, 0.15])
    assert np.array_equal(object_points_M(sc), p)


def test_a_tall_object_held_at_its_top_is_held_though_its_centre_is_far(tall_box_station):
    station, _ = tall_box_station
    judge = GroundTruthJudge.for_station(station, "box", load_trial_config())
    z0 = judge.start(_poses(station, RigidTransform([0.5, 0.0, 0.15]), [0.5, 0.3, 0.5]), None)
    assert z0 == pytest.approx(0.15)  # the memo the supervisor keeps in its Context: the start height
    # Lifted 20 cm; hand_root 12 cm above the box's top, 27 cm from its centre.
    lifted = RigidTransform([0.5, 0.0, 0.35])
    assert judge.check("lift", _poses(station, lifted, [0.5, 0.0, 0.62]), None, z0) == ""
    # The same lift with the hand 45 cm away from every point of the box: not in the hand.
    why = judge.check("lift", _poses(station, lifted, [0.5, 0.45, 0.62]), None, z0)
    assert why.startswith("the object is ") and "from the hand > 20.0 cm" in why
    # Left on the table: not lifted, whatever the distance.
    why = judge.check("lift", _poses(station, RigidTransform([0.5, 0.0, 0.15]), [0.5, 0.0, 0.42]), None, z0)
    assert why == "the object rose 0.0 cm < 5.0 cm"
    # Tipped over (its centre 12 cm lower), or off the table and falling: a fall, with its depth.
    why = judge.check("rotation", _poses(station, RigidTransform([0.5, 0.0, 0.03]), [0.5, 0.0, 0.42]), None, z0)
    assert why == "the object fell 12.0 cm below its start height (a lift needs 5.0 cm)"
    why = judge.check("rotation", _poses(station, RigidTransform([0.5, 0.0, -9.064]), [0.5, 0.0, 0.42]), None, z0)
    assert why == "the object fell 921.4 cm below its start height (a lift needs 5.0 cm)"
