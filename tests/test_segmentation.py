"""Segmentation of the station's cloud (perception.segmentation) and its LeafSystem (station.cloud_source)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system.perception.segmentation import (
    SegmentationError,
    load_segmentation_config,
    segment_object,
)
from dexgrasp_system.station.cloud_source import CloudResult, CloudSource
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.self_filter import RobotSelfFilter, RobotShapes
from dexgrasp_system.station.sim_station import make_sim_station, object_default_pose

SEED = 7


@pytest.fixture(scope="module")
def config():
    return load_segmentation_config()


@pytest.fixture(scope="module")
def scene(config):
    """The sim station and a CloudSource on its camera0.point_cloud, in one diagram, at t = 0."""
    scenario = load_scenario()
    station = make_sim_station(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    robot = builder.AddNamedSystem("self_filter", RobotSelfFilter(RobotShapes(config.robot_margin_m)))
    source = builder.AddNamedSystem("cloud_source", CloudSource(config, X_WC=station.X_WC, seed=SEED))
    for a, b in (("camera0.point_cloud", "point_cloud"), ("panda.state_estimated", "panda.state"),
                 ("allegro.state_estimated", "allegro.state")):
        builder.Connect(station.diagram.GetOutputPort(a), robot.GetInputPort(b))
    builder.Connect(robot.GetOutputPort("point_cloud"), source.GetInputPort("point_cloud"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    p_WP = robot.GetOutputPort("point_cloud").Eval(robot.GetMyContextFromRoot(context)).xyzs().T.copy()
    from_system = source.GetOutputPort("object_cloud").Eval(source.GetMyContextFromRoot(context))
    cloud = segment_object(p_WP, station.X_WC, config, np.random.default_rng(SEED))
    return dict(scenario=scenario, X_WC=station.X_WC, p_WP=p_WP, cloud=cloud, from_system=from_system)


def _to_W(cloud):
    return cloud.p_OP.astype(np.float64) @ cloud.X_WO[:3, :3].T + cloud.X_WO[:3, 3]


def _in_box_M(p_W, scenario):
    """Points expressed in the box's frame M (its centre), and the half extents."""
    X_MW = object_default_pose(scenario.object).inverse().GetAsMatrix4()
    return p_W @ X_MW[:3, :3].T + X_MW[:3, 3], np.array(scenario.object.size) / 2


def test_station_cloud_segments_to_the_box(scene):
    cloud, scenario = scene["cloud"], scene["scenario"]
    assert cloud.p_OP.shape == (2048, 3) and cloud.p_OP.dtype == np.float32
    p_W = _to_W(cloud)
    p_M, half = _in_box_M(p_W, scenario)
    assert np.all(np.abs(p_M) <= half + 3e-3), "points outside the box volume (on the robot or the table?)"
    assert p_W[:, 2].min() > 2e-3, "table points in the object cloud"
    np.testing.assert_allclose(cloud.X_WO[:3, :3], scene["X_WC"].rotation().matrix(), atol=1e-12)
    assert abs(cloud.plane_W[2] - 1) < 1e-3 and abs(cloud.plane_W[3]) < 2e-3


def test_O_is_at_the_centroid_of_all_object_points(scene, config):
    """Recompute the object points from the raw cloud by the box's true volume: same count, same mean."""
    cloud, p_WP = scene["cloud"], scene["p_WP"]
    p_WP = p_WP[np.isfinite(p_WP).all(axis=1)].astype(np.float64)
    p_M, half = _in_box_M(p_WP, scene["scenario"])
    height = p_WP @ np.array(cloud.plane_W[:3]) + cloud.plane_W[3]
    truth = p_WP[np.all(np.abs(p_M) <= half + 3e-3, axis=1) & (height > config.plane_distance_threshold_m)]
    assert cloud.num_points == len(truth)
    np.testing.assert_allclose(cloud.X_WO[:3, 3], truth.mean(axis=0), atol=1e-6)


def test_cloud_source_in_a_diagram_matches_the_function(scene):
    result = scene["from_system"]
    assert isinstance(result, CloudResult) and result.ok and result.failure_reason is None
    np.testing.assert_array_equal(result.cloud.p_OP, scene["cloud"].p_OP)
    np.testing.assert_allclose(result.cloud.X_WO, scene["cloud"].X_WO)
    assert result.cloud.num_points == scene["cloud"].num_points


def test_noisy_station_cloud_still_segments(scene, config):
    rng = np.random.default_rng(3)
    noisy = scene["p_WP"] + 0.002 * rng.standard_normal(scene["p_WP"].shape)
    cloud = segment_object(noisy, scene["X_WC"], config, np.random.default_rng(SEED))
    assert cloud.p_OP.shape == (2048, 3)
    p_M, half = _in_box_M(_to_W(cloud), scene["scenario"])
    outside_m = np.max(np.abs(p_M) - half, axis=1)  # how far each point lies outside the box, m
    # 3 sigma of the noise; FPS favours outliers, and a few noisy table points join at the base.
    assert np.mean(outside_m <= 6e-3) > 0.99 and outside_m.max() < 0.02
    assert np.linalg.norm(cloud.X_WO[:3, 3] - scene["cloud"].X_WO[:3, 3]) < 5e-3
    assert abs(cloud.num_points - scene["cloud"].num_points) < 0.2 * scene["cloud"].num_points


# Synthetic clouds in W: a table grid and box surfaces, seen from a camera above.

X_WC_SYNTH = RigidTransform([0.55, 0.0, 1.0])  # any pose will do for the checks below


def _table(spacing=0.005):
    x, y = np.meshgrid(np.arange(0.25, 0.85, spacing), np.arange(-0.3, 0.3, spacing))
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def _box(center_xy, size=(0.06, 0.06, 0.1), spacing=0.004):
    """Top and side faces of a box standing on the table at center_xy."""
    sx, sy, sz = size
    u = np.arange(-0.5, 0.5 + 1e-9, spacing / max(size))
    a, b = np.meshgrid(u, u)
    a, b = a.ravel(), b.ravel()
    faces = [np.column_stack([a * sx, b * sy, np.full_like(a, sz / 2)])]
    for sign in (-1, 1):
        faces.append(np.column_stack([np.full_like(a, sign * sx / 2), a * sy, b * sz]))
        faces.append(np.column_stack([a * sx, np.full_like(a, sign * sy / 2), b * sz]))
    p = np.unique(np.round(np.concatenate(faces), 5), axis=0)
    return p + [center_xy[0], center_xy[1], sz / 2]


@pytest.mark.parametrize("cloud, message", [
    (np.zeros((0, 3)), "no points in the workspace"),
    (np.full((500, 3), np.nan), "no points in the workspace"),
    (_table(), "object not visible"),
    (_box((0.55, 0.0)), "no table plane found"),
    (np.concatenate([_table(), _box((0.4, -0.15)), _box((0.7, 0.15))]), "ambiguous object"),
])
def test_failures_say_what_happened(config, cloud, message):
    with pytest.raises(SegmentationError, match=message):
        segment_object(cloud, X_WC_SYNTH, config, np.random.default_rng(0))


def test_tiny_object_of_20_points_is_too_few(config):
    tiny = np.random.default_rng(1).uniform(-0.005, 0.005, (20, 3)) + [0.55, 0.0, 0.03]
    with pytest.raises(SegmentationError, match=r"largest cluster has 20 points, need min_object_points"):
        segment_object(np.concatenate([_table(), tiny]), X_WC_SYNTH, config, np.random.default_rng(0))


def test_a_hint_resolves_two_equal_boxes(config):
    cloud = np.concatenate([_table(), _box((0.4, -0.15)), _box((0.7, 0.15))])
    result = segment_object(cloud, X_WC_SYNTH, config, np.random.default_rng(0), hint_p_W=[0.68, 0.1, 0.05])
    assert len(result.cluster_sizes) == 2 and result.cluster_sizes[0] == result.cluster_sizes[1]
    assert np.linalg.norm(result.X_WO[:2, 3] - [0.7, 0.15]) < 5e-3
    assert result.p_OP.shape == (2048, 3)


def test_cloud_source_reports_failures_on_its_output(config):
    """With the camera pose as an input, an empty cloud gives a CloudResult with a reason, not an exception."""
    source = CloudSource(config, seed=0)
    context = source.CreateDefaultContext()
    source.GetInputPort("point_cloud").FixValue(context, AbstractValue.Make(PointCloud(0)))
    source.GetInputPort("camera_pose").FixValue(context, AbstractValue.Make(X_WC_SYNTH))
    result = source.GetOutputPort("object_cloud").Eval(context)
    assert not result.ok and "no points in the workspace" in result.failure_reason
    with pytest.raises(SegmentationError, match="no points in the workspace"):
        result.require()


def test_config_validates_itself(config):
    with pytest.raises(ValueError, match="ambiguity_ratio"):
        dc.replace(config, ambiguity_ratio=1.5)
    with pytest.raises(ValueError, match="crop_min_W"):
        dc.replace(config, crop_min_W=(1.0, 0.0, 0.0))
