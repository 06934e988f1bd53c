"""CR, refinement against the observed cloud and the table (planning/cloud_refine.py), on cases with known
answers: a box's surface cloud and hands placed by sim.sanity.palm_facing_pose at a chosen standoff."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
import yaml

from dexgrasp_system.data.synthesis import Q_OPEN
from dexgrasp_system.grasp.representation import make_grasps
from dexgrasp_system.planning.cloud_refine import CloudRefiner, load_cloud_refine_config
from dexgrasp_system.sim.sanity import palm_facing_pose

BOX = (0.06, 0.09, 0.16)  # extents (m), centred at the origin of O


@pytest.fixture(scope="module")
def box_cloud() -> np.ndarray:
    return np.asarray(trimesh.sample.sample_surface(trimesh.creation.box(BOX), 3000, seed=0)[0])


@pytest.fixture(scope="module")
def refiner() -> CloudRefiner:
    return CloudRefiner()


def facing_grasp(standoff_m: float, z_m: float = 0.0, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The palm facing the box's +x face at height z, its front ``standoff_m`` outside it (negative: inside)."""
    X = palm_facing_pose(np.array([BOX[0] / 2, 0.0, z_m]), np.array([-1.0, 0.0, 0.0]), np.array(up), standoff_m)
    return make_grasps(X[None, :3, 3], X[None, :3, :3], Q_OPEN[None])[0]


def test_a_hand_2cm_inside_the_box_comes_out(refiner, box_cloud):
    g = facing_grasp(-0.02)[None]
    r = refiner.refine(g, box_cloud)
    assert float(r.before["pen"][0]) > 0.5  # summed depth of cloud points inside the hand, m
    assert float(r.after["pen"][0]) < 1e-3
    dx = float(r.grasps_O[0, 0] - g[0, 0])  # out along the face's normal, by about the 2 cm it was inside
    assert 0.015 < dx < 0.03
    assert float(r.after["total"][0]) < 0.2 * float(r.before["total"][0])


def test_a_grasp_already_in_contact_barely_moves(refiner, box_cloud):
    """Once refined (clear of the cloud), refining again moves the hand under 3 mm: against the 1.5-3 cm a
    hand that starts 2 cm inside moves. (Its fingers may still curl on, up to ~0.25 rad, towards contact:
    30 steps do not finish closing them.)"""
    settled = refiner.refine(facing_grasp(0.005)[None], box_cloud).grasps_O
    again = refiner.refine(settled.numpy(), box_cloud)
    assert float(torch.linalg.vector_norm(again.grasps_O[0, :3] - settled[0, :3])) < 3e-3
    assert float(again.after["pen"][0]) < 1e-4 and float(again.after["total"][0]) <= float(again.before["total"][0])


def test_a_grasp_with_nothing_to_fix_does_not_move_at_all(box_cloud):
    """Every energy term zero (no contact term, far from the cloud and the table): Adam gets zero gradients."""
    r = CloudRefiner(load_cloud_refine_config(w_contact=0.0)).refine(facing_grasp(0.10)[None], box_cloud,
                                                                     plane_O=[0.0, 0.0, 1.0, 0.5])
    np.testing.assert_array_equal(r.grasps_O.numpy(), facing_grasp(0.10)[None])
    assert float(r.after["total"][0]) == 0.0


def test_the_table_lifts_a_hand_that_cuts_it(refiner, box_cloud):
    """The palm low on the box, the table at its base: the heel of the hand cuts the table; CR lifts it clear
    (by about 2 cm) without pushing it into the box."""
    plane = [0.0, 0.0, 1.0, BOX[2] / 2]  # z = -0.08 in O, normal up
    g = facing_grasp(0.005, z_m=-0.04)[None]
    r = refiner.refine(g, box_cloud, plane_O=plane)
    assert float(r.before["table"][0]) > 0.1
    assert float(r.after["table"][0]) < 1e-3 and float(r.after["pen"][0]) < 1e-2
    assert 0.01 < float(r.grasps_O[0, 2] - g[0, 2]) < 0.04
    free = refiner.refine(g, box_cloud)  # without the plane the term is off
    assert float(free.after["table"][0]) == 0.0


def test_the_refined_grasp_is_valid(refiner, box_cloud):
    from dexgrasp_system.grasp.rotations import rot6d_to_matrix

    g = np.stack([facing_grasp(s) for s in (-0.02, 0.0, 0.01)])
    g[:, 9:] += 0.8  # some joints beyond their limits
    r = refiner.refine(g, box_cloud)
    R = rot6d_to_matrix(r.grasps_O[:, 3:9])
    np.testing.assert_allclose(torch.cat([R[..., 0], R[..., 1]], -1), r.grasps_O[:, 3:9], atol=1e-9)
    assert (r.grasps_O[:, 9:] >= refiner.q_lo - 1e-12).all() and (r.grasps_O[:, 9:] <= refiner.q_hi + 1e-12).all()


def test_bad_inputs_are_refused(refiner, box_cloud, tmp_path):
    g = facing_grasp(0.0)[None]
    bad = g.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        refiner.refine(bad, box_cloud)
    with pytest.raises(ValueError, match="non-empty"):
        refiner.refine(g, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="has no normal"):
        refiner.refine(g, box_cloud, plane_O=[0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="steps=-1"):
        load_cloud_refine_config(steps=-1)
    (tmp_path / "cr.yaml").write_text("steps: 3\n")
    with pytest.raises(ValueError, match="missing"):
        load_cloud_refine_config(tmp_path / "cr.yaml")


def test_the_pregrasp_retreat_is_the_stations_own():
    """CR's table term guards the pre-grasp the arm passes through: one number, in controllers/ik.yaml."""
    from dexgrasp_system.planning.ik_config import load_ik_config

    assert load_cloud_refine_config().pregrasp_retreat_m == load_ik_config().pregrasp_retreat_m
    assert load_cloud_refine_config(pregrasp_retreat_m=0.05).pregrasp_retreat_m == 0.05  # an override still wins
    own = yaml.safe_load((Path(__file__).parents[1] / "dexgrasp_system/planning/cloud_refine.yaml").read_text())
    assert "pregrasp_retreat_m" not in own
