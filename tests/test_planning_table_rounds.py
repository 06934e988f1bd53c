"""The table check in any frame (PlaneFilter) and the planner's filtered draws (PlannerConfig.table_rounds).

PlaneFilter is checked against TableFilter in W on the same grasps seen from a rotated frame; the draws
against the single-batch plan of the same seed, and against counting by hand what a filter keeps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from dexgrasp_system.grasp.frames import rigid_transform_to_grasp, transform_grasps
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.planning.grasp_filter import PlaneFilter, TableFilter, rotation_onto_z
from dexgrasp_system.planning.ik_config import load_ik_config
from dexgrasp_system.planning.planner import GraspPlanner, PlannerConfig
from dexgrasp_system.sim.protocol import load_protocol

torch.set_num_threads(1)
IK = load_ik_config()
CLOSING = load_protocol("strict").closing_targets
K = 64
CONFIG = PlannerConfig(diffusion=DiffusionConfig(num_train_timesteps=6, ddim_steps=3), esr_steps=3, esr_delta=0.01)


def _grasps_W(n: int, seed: int) -> np.ndarray:
    """n hands 0-25 cm above the table z = 0 in random orientations, at the open preshape."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        R = RotationMatrix(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)))
        p = [rng.uniform(0.3, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.25)]
        out.append(rigid_transform_to_grasp(RigidTransform(R, p), np.asarray(IK.pregrasp_q_allegro)))
    return np.stack(out)


@pytest.mark.parametrize("n", [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (0.0, -0.786, -0.618), (0.6, 0.0, 0.8)])
def test_the_rotation_takes_the_normal_onto_z(n):
    n = np.asarray(n) / np.linalg.norm(n)
    R = rotation_onto_z(n)
    np.testing.assert_allclose(R @ n, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_the_plane_filter_in_a_turned_frame_agrees_with_the_table_filter_in_w():
    g_W = _grasps_W(40, 0)
    table = (0.0, 0.0, 1.0, 0.0)
    ref = TableFilter(table, IK.pregrasp_retreat_m, CLOSING, IK.table_clearance_m).check(g_W)
    assert 0 < ref.keep.sum() < len(g_W)  # both answers occur, so agreement means something
    # F: a frame turned and moved so that the table's normal points along -y and -z of F, as in the
    # planner's O (the camera's axes) on toy_plane
    X_FW = RigidTransform(RollPitchYaw(2.24, 0.3, -0.7), [0.1, -0.4, 0.9]).GetAsMatrix4()
    n_F = X_FW[:3, :3] @ np.array(table[:3])
    p_F = X_FW[:3, 3]  # the image of the point (0, 0, 0) of the table
    plane_F = np.append(n_F, -n_F @ p_F)
    got = PlaneFilter(plane_F, IK.pregrasp_retreat_m, CLOSING, IK.table_clearance_m).check(
        transform_grasps(X_FW, g_W))
    np.testing.assert_allclose(got.min_height_m, ref.min_height_m, atol=1e-9)
    np.testing.assert_array_equal(got.keep, ref.keep)


def test_the_plane_filter_refuses_a_bad_plane_and_takes_no_grasps():
    for bad in [(0, 0, 2, 0), (0, 0, np.nan, 0), (0, 1, 0)]:
        with pytest.raises(ValueError, match="unit normal"):
            PlaneFilter(bad, IK.pregrasp_retreat_m, CLOSING)
    f = PlaneFilter((0, -1, 0, 0.02), IK.pregrasp_retreat_m, CLOSING)
    assert f.keep(np.zeros((0, 25))).shape == (0,)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    torch.manual_seed(0)
    sampler = DexSampler(DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8, ff_mult=1, num_bps=K,
                                          num_context_tokens=4))
    return GraspPlanner(sampler=sampler, evaluator=DexEvaluator(DexEvaluatorConfig(width=16, num_blocks=1,
                                                                                   num_bps=K)),
                        bps=BpsBasis.make(K, 0.2, 0), normalizer=GraspNormalizer(np.full(16, -0.5), np.full(16, 1.5)),
                        config=CONFIG)


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    d = np.random.default_rng(0).standard_normal((128, 3))
    return 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True)


def _rounds(planner, rounds: int) -> GraspPlanner:
    return planner.with_config(table_rounds=rounds)


def test_one_round_or_a_filter_that_keeps_nothing_is_the_plain_plan(planner, cloud):
    plain = planner.plan(cloud, 8, "dexs-bps-esr2", seed=3)
    for p, keep in ((_rounds(planner, 1), lambda g: g[:, 0] > 0), (_rounds(planner, 4), lambda g: g[:, 0] > 9)):
        got = p.plan(cloud, 8, "dexs-bps-esr2", seed=3, candidate_filter=keep)
        np.testing.assert_array_equal(got.grasps_O, plain.grasps_O)
        np.testing.assert_array_equal(got.scores, plain.scores)
    # no filter: table_rounds is unused
    np.testing.assert_array_equal(_rounds(planner, 4).plan(cloud, 8, "dexs-bps-esr2", seed=3).grasps_O,
                                  plain.grasps_O)


def test_more_rounds_return_the_grasps_the_filter_passes(planner, cloud):
    calls = []

    def keep(g):  # about half the hands, by the side of O they sit on
        calls.append(len(g))
        return g[:, 0] > 0

    one = planner.plan(cloud, 16, "dexs-bps", seed=5)
    n_one = int((one.grasps_O[:, 0] > 0).sum())
    assert 0 < n_one < 16
    got = _rounds(planner, 6).plan(cloud, 16, "dexs-bps", seed=5, candidate_filter=keep)
    assert got.grasps_O.shape == (16, 25)
    assert (got.grasps_O[:, 0] > 0).sum() > n_one
    assert 2 <= len(calls) <= 6 and set(calls) == {16}  # a batch of num_grasps x pool per round, no more rounds
    # what passed in the first batch is still there (it is kept first, in the order drawn)
    kept_first = one.grasps_O[one.grasps_O[:, 0] > 0]
    for g in kept_first:
        assert np.abs(got.grasps_O - g).max(axis=1).min() < 1e-6
    # the scores are the evaluator's of what is returned, best first
    assert np.all(np.diff(got.scores) <= 0)


def test_table_rounds_and_the_filters_answer_are_checked(planner, cloud):
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="table_rounds"):
            dataclasses.replace(CONFIG, table_rounds=bad)
    with pytest.raises(ValueError, match="candidate_filter returned shape"):
        _rounds(planner, 2).plan(cloud, 4, "dexs-bps", seed=0, candidate_filter=lambda g: np.ones(3, bool))


def test_the_stations_planner_filters_with_the_selectors_own_table_check():
    """trial_runner's filter for table_rounds is the check station/grasp_selector.py applies afterwards: the
    IK config's retreat and clearance and the trial's closing protocol, for the plane in O."""
    from dexgrasp_system.station.trial_motion import load_trial_config
    from dexgrasp_system.station.trial_runner import table_filter_factory

    g_W = _grasps_W(30, 1)
    selector = TableFilter((0, 0, 1, 0), IK.pregrasp_retreat_m,
                           load_protocol(load_trial_config().closing_protocol).closing_targets, IK.table_clearance_m)
    X_OW = RigidTransform(RollPitchYaw(-1.9, 0.2, 0.4), [0.0, 0.05, 0.7]).GetAsMatrix4()
    n_O = X_OW[:3, :3] @ np.array([0.0, 0.0, 1.0])
    plane_O = np.append(n_O, -n_O @ X_OW[:3, 3])
    keep = table_filter_factory()(plane_O).keep(transform_grasps(X_OW, g_W))
    np.testing.assert_array_equal(keep, selector.check(g_W).keep)
    assert 0 < keep.sum() < len(keep)
