"""Torch hand kinematics, surface points and SDF, checked against Drake on the same URDF."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexgrasp_system.hand import (
    ALLEGRO_JOINT_NAMES,
    HandSdf,
    allegro_kinematics,
    contact_candidates,
    sample_surface_points,
)
from dexgrasp_system.hand.urdf import read_urdf
from dexgrasp_system.robot_models import position_indices


@pytest.fixture(scope="module")
def kin():
    return allegro_kinematics()


def random_q(kin, n, rng):
    lo, hi = kin.limits(dtype=torch.float64)
    return torch.as_tensor(rng.uniform(lo.numpy(), hi.numpy(), size=(n, 16)))


def set_hand_q(plant, ctx, q):
    full = plant.GetPositions(ctx)
    full[position_indices(plant, ALLEGRO_JOINT_NAMES)] = q
    plant.SetPositions(ctx, full)


def test_torch_fk_equals_drake_on_random_configurations(kin, hand_plant, rng):
    _, plant, _, inst = hand_plant
    ctx = plant.CreateDefaultContext()
    q = random_q(kin, 120, rng)
    X_HL = kin.forward(q).numpy()
    H = plant.GetFrameByName("hand_root", inst)
    worst = 0.0
    for b in range(q.shape[0]):
        set_hand_q(plant, ctx, q[b].numpy())
        for i, link in enumerate(kin.links):
            X_ref = plant.CalcRelativeTransform(ctx, H, plant.GetFrameByName(link, inst)).GetAsMatrix4()
            worst = max(worst, np.abs(X_HL[b, i] - X_ref).max())
    print(f"torch FK vs Drake CalcRelativeTransform: max abs difference {worst:.2e} over 120 x {len(kin.links)} poses")
    assert worst < 1e-6


def test_fk_and_sdf_gradients_pass_finite_difference_checks(kin, rng):
    q = random_q(kin, 3, rng).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: kin.forward(x)[:, -4:, :3, 3], (q,), eps=1e-6, atol=1e-6)
    sdf = HandSdf(kin)
    p = (torch.as_tensor(rng.uniform(-0.08, 0.08, size=(3, 20, 3))) + torch.tensor([0.0, 0.0, 0.15]))
    p.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: sdf(a, b), (q, p), eps=1e-7, atol=1e-5)


def test_sdf_matches_drake_signed_distance_and_signs(kin, hand_plant, rng):
    diagram, plant, scene_graph, _ = hand_plant
    dctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(dctx)
    sgctx = scene_graph.GetMyContextFromRoot(dctx)
    sdf = HandSdf(kin)
    for q in random_q(kin, 4, rng):
        set_hand_q(plant, pctx, q.numpy())
        query = scene_graph.get_query_output_port().Eval(sgctx)
        # Points near the hand: uniform in its bounding region, plus points near sampled surface points.
        surf = sample_surface_points(kin, 256, seed=1).posed(kin, q[None])[0].numpy()
        near = surf + rng.normal(scale=0.004, size=surf.shape)
        box = rng.uniform([-0.08, -0.1, -0.02], [0.12, 0.1, 0.3], size=(200, 3))
        pts = np.concatenate([near, box])
        ours = sdf(q[None], torch.as_tensor(pts)[None])[0].numpy()
        ref = np.array([min(r.distance for r in query.ComputeSignedDistanceToPoint(p, np.inf)) for p in pts])
        assert np.abs(ours - ref).max() < 1e-6
        assert (ours < 0).any() and (ours > 0).any()
        on_surface = sdf(q[None], torch.as_tensor(surf)[None])[0].numpy()
        assert on_surface.max() < 1e-9  # surface points are on or inside (another primitive) the hand
    palm_centre = torch.tensor([[[-0.0093, 0.0, 0.095 - 0.0475]]], dtype=torch.float64)
    assert sdf(torch.zeros(1, 16, dtype=torch.float64), palm_centre).item() == pytest.approx(-0.0408 / 2)
    far = torch.tensor([[[1.0, 0.0, 0.0]]], dtype=torch.float64)
    assert sdf(torch.zeros(1, 16, dtype=torch.float64), far).item() > 0.9


def test_culled_penetration_equals_the_dense_sdf_in_value_and_gradient(kin, rng):
    """HandSdf.penetration evaluates only points within a primitive's bounding sphere; the result
    and its gradients must equal relu(-phi) summed over every point, computed densely."""
    sdf = HandSdf(kin)
    q = random_q(kin, 6, rng).requires_grad_(True)
    # Points around the hand, many of them inside the palm and fingers (and some far away).
    p = torch.as_tensor(rng.normal(scale=0.05, size=(6, 300, 3)) + [0.0, 0.0, 0.07]).requires_grad_(True)
    dense = torch.relu(-sdf(q, p)).sum(1)
    culled = sdf.penetration(q, p)
    assert (dense > 0).all()  # the check is not vacuous
    assert torch.allclose(culled, dense, atol=1e-12)
    for a, b in zip(torch.autograd.grad(dense.sum(), (q, p)), torch.autograd.grad(culled.sum(), (q, p)), strict=True):
        assert torch.allclose(a, b, atol=1e-10)
    # All points far outside: zero penetration, zero (not missing) gradients.
    far = (p.detach() + 5.0).requires_grad_(True)
    out = sdf.penetration(q, far)
    assert (out == 0).all()
    g_q, g_p = torch.autograd.grad(out.sum(), (q, far))
    assert (g_q == 0).all() and (g_p == 0).all()
    with pytest.raises(ValueError, match="p_HQ must have shape"):
        sdf.penetration(q, p[:, :, :2])


def test_point_depths_and_deepest_equal_the_dense_sdf(kin, rng):
    """HandSdf.point_depths (culled) is relu(-phi) per point and deepest its maximum over the points, against
    the dense SDF; a point 5 m away has depth 0, and a grasp with no point inside has deepest 0."""
    sdf = HandSdf(kin)
    q = random_q(kin, 5, rng)
    p = torch.as_tensor(rng.normal(scale=0.05, size=(5, 200, 3)) + [0.0, 0.0, 0.07])
    p[-1] += 5.0  # the last grasp's points are all far outside
    dense = torch.relu(-sdf(q, p))
    per_point = sdf.point_depths(q, p)
    assert per_point.shape == (5, 200)
    assert (dense[:-1].amax(1) > 0.005).all()  # several points lie well inside the first four hands
    assert torch.allclose(per_point, dense, atol=1e-12)
    assert torch.allclose(sdf.deepest(q, p), dense.amax(1), atol=1e-12)
    assert sdf.deepest(q, p)[-1] == 0


def test_contact_candidates_lie_on_the_grasping_surfaces(kin, rng):
    cand = contact_candidates(kin)
    assert len(cand) == len(contact_candidates(kin))  # fixed, deterministic
    assert torch.equal(cand.p_LP, contact_candidates(kin).p_LP)
    assert len(cand) >= 80
    sdf = HandSdf(kin)
    q = random_q(kin, 2, rng)
    p = cand.posed(kin, q)
    per_shape = sdf.per_shape(q, p)
    # Each candidate lies on the surface of some primitive ...
    assert per_shape.abs().min(dim=-1).values.max() < 1e-9
    # ... and its normal points out of the hand: moving 2 mm along it increases the distance.
    X = kin.forward(q)[:, cand.link_idx]
    n_H = (X[..., :3, :3] @ cand.n_LP.to(q)[None, :, :, None])[..., 0]
    assert (sdf(q, p + 0.002 * n_H) > sdf(q, p)).float().mean() > 0.95


def test_surface_points_are_seeded_and_cover_every_primitive(kin):
    a, b = sample_surface_points(kin, 512, seed=3), sample_surface_points(kin, 512, seed=3)
    assert torch.equal(a.p_LP, b.p_LP)
    assert not torch.equal(a.p_LP, sample_surface_points(kin, 512, seed=4).p_LP)
    assert set(a.link_idx.tolist()) == {kin.link_index[s.link] for s in kin.model.shapes}
    with pytest.raises(ValueError, match="at least the number of primitives"):
        sample_surface_points(kin, 3)


def test_bad_joint_inputs_raise_clear_errors(kin):
    with pytest.raises(ValueError, match=r"shape \(B, 16\)"):
        kin.forward(torch.zeros(2, 15))
    with pytest.raises(ValueError, match="NaN"):
        kin.forward(torch.full((1, 16), float("nan")))
    with pytest.raises(ValueError, match="p_HQ must have shape"):
        HandSdf(kin)(torch.zeros(1, 16), torch.zeros(2, 5, 3))


def test_urdf_reader_reports_problems(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_urdf(tmp_path / "none.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ValueError, match="not valid XML"):
        read_urdf(broken)
    prismatic = tmp_path / "p.urdf"
    prismatic.write_text("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='prismatic'>"
                         "<parent link='a'/><child link='b'/></joint></robot>")
    with pytest.raises(ValueError, match="unsupported type 'prismatic'"):
        read_urdf(prismatic)
