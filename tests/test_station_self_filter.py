"""The station's self-filter: the robot's own camera points, against Drake's own point queries."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system import robot_models
from dexgrasp_system.drake_release import add_plant_and_scene_graph
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.perception.segmentation import SegmentationConfig, load_segmentation_config
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.self_filter import RobotSelfFilter, RobotShapes

MARGIN = 0.015


@pytest.fixture(scope="module")
def shapes():
    return RobotShapes(MARGIN)


def _robot_at(q_panda, q_hand):
    """A plant of the robot and a context at (q_panda, q_hand), for placing test points on its bodies."""
    builder = DiagramBuilder()
    plant, _ = add_plant_and_scene_graph(builder)
    robot_models.add_robot(plant)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    q[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = q_panda
    q[robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)] = q_hand
    plant.SetPositions(ctx, q)
    return plant, ctx


def _drake_distances(q_panda, q_hand, p_WP):
    """Each point's smallest signed distance to the robot's collision geometry (Panda, mount, Allegro), by
    SceneGraph's own ComputeSignedDistanceToPoint: the independent reference."""
    builder = DiagramBuilder()
    plant, sg = add_plant_and_scene_graph(builder)
    inst = robot_models.add_robot(plant)
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    q = plant.GetPositions(pctx)
    q[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = q_panda
    q[robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)] = q_hand
    plant.SetPositions(pctx, q)
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    insp = query.inspector()
    robot = {gid for m in (inst.panda, inst.mount, inst.allegro) for b in plant.GetBodyIndices(m)
             for gid in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    out = []
    for p in p_WP:
        ds = [r.distance for r in query.ComputeSignedDistanceToPoint(p, threshold=0.2) if r.id_G in robot]
        out.append(min(ds) if ds else np.inf)
    assert insp.num_geometries() > len(robot)  # the table is there too, and not counted
    return np.array(out)


def test_points_on_the_robot_match_drakes_signed_distances(shapes):
    sc = load_scenario()
    rng = np.random.default_rng(0)
    q_panda = np.array(sc.q_home_panda) + rng.uniform(-0.3, 0.3, 7)
    q_hand = np.array(sc.q_home_allegro) + rng.uniform(0.0, 0.4, 16)
    # Points around the hand and the arm, many within a few cm of a surface.
    plant, ctx = _robot_at(q_panda, q_hand)
    centres = [plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(n)).translation()
               for n in ("palm_link", "link_3_tip", "link_15_tip", "panda_link5", "panda_link7")]
    p = np.concatenate([c + rng.normal(scale=0.04, size=(300, 3)) for c in centres])
    d = _drake_distances(q_panda, q_hand, p)
    got = shapes.on_robot(p, q_panda, q_hand)
    clear = np.abs(d - MARGIN) > 1e-6  # away from the boundary, where rounding may go either way
    assert 0.2 < got.mean() < 0.8
    np.testing.assert_array_equal(got[clear], (d <= MARGIN)[clear])


def test_the_filter_drops_the_hand_and_keeps_a_tall_object_whole(shapes):
    """At the observe (home) pose: points on the hand go, every point of a 25 cm can beside it stays."""
    sc = load_scenario()
    rng = np.random.default_rng(1)
    plant, ctx = _robot_at(sc.q_home_panda, sc.q_home_allegro)
    X_WP: RigidTransform = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("palm_link"))
    palm = X_WP.multiply(rng.uniform([-0.02, -0.05, -0.09], [0.0, 0.05, 0.0], size=(200, 3)).T).T
    theta, z = rng.uniform(0, 2 * np.pi, 500), rng.uniform(0.0, 0.25, 500)
    can = np.stack([0.55 + 0.0375 * np.cos(theta), 0.0375 * np.sin(theta), z], axis=1)
    assert np.all(_drake_distances(sc.q_home_panda, sc.q_home_allegro, can) > MARGIN)
    cloud = PointCloud(700 + 5, Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = np.concatenate([palm, can, np.full((5, 3), np.nan)]).T
    f = RobotSelfFilter(shapes)
    fctx = f.CreateDefaultContext()
    f.GetInputPort("point_cloud").FixValue(fctx, cloud)
    f.GetInputPort("panda.state").FixValue(fctx, np.concatenate([sc.q_home_panda, np.zeros(7)]))
    f.GetInputPort("allegro.state").FixValue(fctx, np.concatenate([sc.q_home_allegro, np.zeros(16)]))
    kept = f.GetOutputPort("point_cloud").Eval(fctx).xyzs().T
    assert len(kept) == 500
    np.testing.assert_allclose(np.sort(kept[:, 2]), np.sort(can[:, 2]), atol=1e-6)
    # The workspace crop keeps the can's top now that the hand is removed by shape, not by height.
    cfg = load_segmentation_config()
    assert cfg.crop_max_W[2] > can[:, 2].max()
    # With the workspace box applied first, a point outside it goes too, and the can stays whole.
    far = np.array([[0.0, 0.0, 1.5]])
    cloud2 = PointCloud(len(can) + 1, Fields(BaseField.kXYZs))
    cloud2.mutable_xyzs()[:] = np.concatenate([can, far]).T
    f2 = RobotSelfFilter(shapes, cfg)
    ctx2 = f2.CreateDefaultContext()
    f2.GetInputPort("point_cloud").FixValue(ctx2, cloud2)
    f2.GetInputPort("panda.state").FixValue(ctx2, np.concatenate([sc.q_home_panda, np.zeros(7)]))
    f2.GetInputPort("allegro.state").FixValue(ctx2, np.concatenate([sc.q_home_allegro, np.zeros(16)]))
    assert len(f2.GetOutputPort("point_cloud").Eval(ctx2).xyzs().T) == len(can)


def test_bad_margins_are_refused():
    with pytest.raises(ValueError, match="margin_m"):
        RobotShapes(-0.01)
    raw = {k: v for k, v in vars(load_segmentation_config()).items()}
    with pytest.raises(ValueError, match="robot_margin_m"):
        SegmentationConfig(**{**raw, "robot_margin_m": float("nan")})
