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
from dexgrasp_system.planning.cloud_refine import CloudRefiner, load_cloud_refine_config, nearest_indices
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


def test_a_hand_sunk_deep_into_a_large_box_comes_out_only_with_the_inside_term():
    """5 cm inside a 24 cm cube, hardly any surface point lies inside the hand, so pen (the default energy's
    guard; the inside term is off, cloud_refine.yaml says why) does not see it and leaves the hand where it
    is; the inside term (each hand point against its nearest cloud points' outward normals) pushes it out
    along the face's normal, by about the 5 cm it is in."""
    side = 0.24
    cloud = np.asarray(trimesh.sample.sample_surface(trimesh.creation.box((side,) * 3), 4000, seed=0)[0])
    X = palm_facing_pose(np.array([side / 2, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), -0.05)
    g = make_grasps(X[None, :3, 3], X[None, :3, :3], Q_OPEN[None])
    blind = CloudRefiner().refine(g, cloud)
    assert float(blind.before["pen"][0]) < 0.05 and abs(float(blind.grasps_O[0, 0] - g[0, 0])) < 1e-3
    assert float(blind.before["inside"][0]) == 0.0
    r = CloudRefiner(load_cloud_refine_config(w_inside=10.0)).refine(g, cloud)
    assert float(r.before["inside"][0]) > 1.0  # summed depth of hand points behind the faces, m
    assert float(r.after["inside"][0]) < 0.02 * float(r.before["inside"][0])
    assert 0.03 < float(r.grasps_O[0, 0] - g[0, 0]) < 0.06


def test_nearest_indices_match_brute_force():
    """The KD-tree search against numpy's exhaustive one: the nearest point, and the k nearest in order."""
    rng = np.random.default_rng(3)
    points, queries = rng.normal(size=(500, 3)), rng.normal(size=(4, 30, 3))
    d = np.linalg.norm(queries[:, :, None] - points[None, None], axis=-1)  # (4, 30, 500)
    got = nearest_indices(torch.as_tensor(queries), torch.as_tensor(points))
    assert got.shape == (4, 30) and np.array_equal(got.numpy(), d.argmin(-1))
    got_k = nearest_indices(torch.tensor(queries, requires_grad=True), torch.as_tensor(points), k=5)
    assert got_k.shape == (4, 30, 5) and np.array_equal(got_k.numpy(), np.argsort(d, -1)[..., :5])
    for k in (0, 501):
        with pytest.raises(ValueError, match="must be in"):
            nearest_indices(torch.as_tensor(queries), torch.as_tensor(points), k=k)


def test_surface_normals_point_out_of_a_sphere_and_a_box():
    from dexgrasp_system.planning.cloud_refine import surface_normals

    rng = np.random.default_rng(0)
    d = rng.standard_normal((800, 3))
    sphere = torch.as_tensor(0.05 * d / np.linalg.norm(d, axis=1, keepdims=True))
    n = surface_normals(sphere, 16)
    assert torch.allclose(torch.linalg.vector_norm(n, dim=1), torch.ones(800, dtype=n.dtype))
    assert float((n * sphere / 0.05).sum(dim=1).min()) > 0.95  # the radial direction
    box, faces = trimesh.sample.sample_surface(trimesh.creation.box(BOX), 3000, seed=1)
    box = np.asarray(box)
    agree = (surface_normals(torch.as_tensor(box), 16).numpy() * trimesh.creation.box(BOX).face_normals[faces]).sum(1)
    # a point's distance to its face's nearest edge: the second smallest of |(|p| - half extent)| over the axes
    to_edge = np.sort(np.abs(np.abs(box) - np.array(BOX) / 2), axis=1)[:, 1]
    flat = to_edge > 0.01  # its 16 neighbours all on its own face
    assert flat.sum() > 1000 and agree[flat].min() > 0.95  # the face's normal, outward
    assert np.mean(agree > 0.5) > 0.95  # near the edges the neighbourhood spans two faces: tilted, still outward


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
