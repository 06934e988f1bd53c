"""Grasp synthesis: the object SDF, the energy terms, and the annealed optimiser."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from dexgrasp_system.data.object_sdf import ObjectSdf
from dexgrasp_system.data.synthesis import GraspEnergy, initial_grasps, load_synthesis_config, synthesize
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec


def _box_model(size=(0.06, 0.08, 0.12), mass=0.3):
    mesh = trimesh.creation.box(size)
    return ObjectModel(ObjectSpec("box", "box"), mesh, [np.asarray(mesh.vertices)], mass,
                       mesh.moment_inertia * mass / mesh.mass)


def _analytic_box_sdf(p, half):
    d = np.abs(p) - half
    return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(axis=-1), 0)


def test_object_sdf_matches_the_analytic_box_distance(rng):
    half = np.array([0.03, 0.04, 0.06])
    sdf = ObjectSdf(trimesh.creation.box(2 * half), resolution=64, margin_m=0.05)
    p = rng.uniform(-0.12, 0.12, size=(2000, 3))  # inside, near and beyond the grid
    ours = sdf(torch.as_tensor(p, dtype=torch.float32)).numpy()
    ref = _analytic_box_sdf(p, half)
    cell = (2 * half.max() + 0.1) / 63
    inside_grid = np.all(np.abs(p) <= half + 0.05, axis=1)
    assert np.abs(ours - ref)[inside_grid].max() < cell  # trilinear error is below a cell
    assert np.all(np.sign(ours[np.abs(ref) > cell]) == np.sign(ref[np.abs(ref) > cell]))
    n = sdf.normals(torch.tensor([[0.05, 0.0, 0.0], [0.0, 0.0, -0.09], [0.3, 0.0, 0.0]])).numpy()
    assert np.allclose(n, [[1, 0, 0], [0, 0, -1], [1, 0, 0]], atol=1e-3)  # the last one beyond the grid


def test_energy_terms_have_their_meaning():
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=4, iterations=1)
    energy = GraspEnergy(obj, cfg)
    rng = np.random.default_rng(0)
    g = torch.as_tensor(initial_grasps(obj, 4, cfg, rng), dtype=torch.float32)
    x = energy.norm.normalize(g)
    c = torch.zeros(4, cfg.num_contacts, dtype=torch.long)
    e = energy(x, c)
    assert set(e) == {"fc", "dis", "pen", "spen", "joints", "total"}
    assert all(v.shape == (4,) and torch.isfinite(v).all() and (v >= 0).all() for v in e.values())
    assert (e["joints"] == 0).all()  # initial grasps are within the joint limits
    # Joint-limit violations are measured in radians beyond the limits.
    over = g.clone()
    over[:, 9 + 1] = energy.q_hi[1] + 0.3
    assert torch.allclose(energy(energy.norm.normalize(over), c)["joints"], torch.full((4,), 0.3), atol=1e-4)
    # Pushing each hand 3 cm along its palm normal (+x of H) into the box makes object points penetrate it.
    inside = g.clone()
    inside[:, :3] += 0.03 * g[:, 3:6]  # rot6d's first column is R_MH's x axis
    assert (energy(energy.norm.normalize(inside), c)["pen"] > e["pen"]).all()


def test_penetration_energy_equals_a_dense_reference():
    """E_pen = sum relu(-phi_hand) over object points + sum relu(-phi_object) over hand points,
    recomputed here densely with per-point poses (the energy culls and groups points by link)."""
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=6, iterations=1)
    energy = GraspEnergy(obj, cfg)
    g = torch.as_tensor(initial_grasps(obj, 6, cfg, np.random.default_rng(1)), dtype=torch.float32)
    g[:, :3] += 0.06 * g[:, 3:6]  # 6 cm towards the box along the palm normal, so that both terms are active
    c = torch.zeros(6, cfg.num_contacts, dtype=torch.long)
    e = energy(energy.norm.normalize(g), c)
    t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9]).to(g), g[:, 9:]
    p_HQ = torch.einsum("bji,bpj->bpi", R, energy.p_MQ[None] - t[:, None])
    ref = torch.relu(-energy.hand_sdf(q, p_HQ)).sum(1)
    X = energy.kin.forward(q)[:, energy.hand_pts.link_idx]
    p_HP = (X[..., :3, :3] @ energy.hand_pts.p_LP.to(g)[None, ..., None])[..., 0] + X[..., :3, 3]
    p_MP = torch.einsum("bij,bpj->bpi", R, p_HP) + t[:, None]
    ref = ref + torch.relu(-energy.obj_sdf(p_MP)).sum(1)
    assert (ref > 0).all()
    assert torch.allclose(e["pen"], ref, rtol=1e-4, atol=1e-6)
    dense_energy = GraspEnergy(obj, cfg, culled_penetration=False)
    dense = dense_energy(energy.norm.normalize(g), c)
    assert torch.allclose(dense["pen"], e["pen"], rtol=1e-5, atol=1e-7)
    # Gradients too: the culled path places and tests points without autograd, then re-places the few inside.
    grads = []
    for en in (energy, dense_energy):
        x = energy.norm.normalize(g).requires_grad_(True)
        grads.append(torch.autograd.grad(en(x, c)["pen"].sum(), x)[0])
    assert grads[0].abs().max() > 0
    assert torch.allclose(grads[0], grads[1], rtol=1e-4, atol=1e-5 * grads[1].abs().max().item())


def test_bench_datagen_times_both_penetration_paths():
    from dexgrasp_system.bench.datagen import _energy_rows

    rows = _energy_rows(batch=4, repeats=2)
    assert [r["source"] for r in rows] == ["culled", "dense"]
    assert all(r["median_ms"] > 0 and np.isfinite(r["speedup"]) for r in rows)


def test_synthesis_lowers_the_energy_and_is_seeded():
    obj = _box_model()
    few = load_synthesis_config(batch_size=8, iterations=1)
    many = load_synthesis_config(batch_size=8, iterations=150, step_decay_every=2, temperature_decay_every=1)
    start = synthesize(obj, 8, seed=3, config=few)
    end = synthesize(obj, 8, seed=3, config=many)
    assert np.median(end.energies["total"]) < 0.5 * np.median(start.energies["total"])
    again = synthesize(obj, 8, seed=3, config=many)
    assert np.array_equal(end.grasps_M, again.grasps_M)
    assert end.grasps_M.shape == (8, 25) and end.passed.dtype == bool
    passed = (end.energies["fc"] < many.filter_fc) & (end.energies["dis"] < many.filter_dis) & \
        (end.energies["pen"] < many.filter_pen)
    assert np.array_equal(passed, end.passed)


def test_synthesis_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="batch_size"):
        load_synthesis_config(batch_size=0)
    with pytest.raises(ValueError, match="unknown"):
        load_synthesis_config(not_a_field=1)
    with pytest.raises(ValueError, match="num_grasps"):
        synthesize(_box_model(), 0, seed=0)


def test_penetration_energy_is_zero_with_a_gradient_when_nothing_penetrates():
    """Far from the object, no hand point is inside it (the culled path selects none) and no object
    point is inside the hand: E_pen is exactly 0 and the energy still differentiates."""
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=3, iterations=1)
    energy = GraspEnergy(obj, cfg)
    g = torch.as_tensor(initial_grasps(obj, 3, cfg, np.random.default_rng(2)), dtype=torch.float32)
    g[:, :3] += 1.0  # a metre away
    x = energy.norm.normalize(g).requires_grad_(True)
    e = energy(x, torch.zeros(3, cfg.num_contacts, dtype=torch.long))
    assert (e["pen"] == 0).all()
    (grad,) = torch.autograd.grad(e["total"].sum(), x)
    assert torch.isfinite(grad).all() and grad.abs().max() > 0


def test_palms_can_be_started_on_the_top_and_sides_only():
    """min_normal_z: no palm starts under the object (each faces a point whose normal has z >= the bound)."""
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=4, iterations=1)
    g = initial_grasps(obj, 40, cfg, np.random.default_rng(3), min_normal_z=-0.2)
    approach_z = g[:, 5]  # rot6d's first column is R_MH's x axis, the palm normal: its z component
    # The palm faces -n within init_angle of it, so its approach points down or sideways, never up much.
    assert (approach_z <= np.sin(cfg.init_angle_rad) + 0.2 + 1e-6).all()
    free = initial_grasps(obj, 40, cfg, np.random.default_rng(3))
    assert free[:, 5].max() > approach_z.max()  # unrestricted starts include palms facing up at the base
    with pytest.raises(ValueError, match="have normal z >= 1.5"):
        initial_grasps(obj, 4, cfg, np.random.default_rng(0), min_normal_z=1.5)


def test_a_table_plane_adds_the_hands_depth_below_it_to_the_penetration():
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=4, iterations=1)
    g = torch.as_tensor(initial_grasps(obj, 4, cfg, np.random.default_rng(5)), dtype=torch.float32)
    c = torch.zeros(4, cfg.num_contacts, dtype=torch.long)
    free = GraspEnergy(obj, cfg)
    x = free.norm.normalize(g)
    far_below = GraspEnergy(obj, cfg, table_z_M=-10.0)  # a table 10 m down: nothing changes
    assert torch.allclose(far_below(x, c)["pen"], free(x, c)["pen"])
    above = GraspEnergy(obj, cfg, table_z_M=10.0)  # every hand point 10 m "below the table"
    extra = above(x, c)["pen"] - free(x, c)["pen"]
    z = above._place_hand_points(g[:, 9:], above.kin.forward(g[:, 9:]), rot6d_to_matrix(g[:, 3:9]), g[:, :3])[..., 2]
    assert torch.allclose(extra, (10.0 - z).sum(1), rtol=1e-4)


def test_the_table_can_also_be_kept_clear_at_the_closing_target():
    """table_closing_rad: the hand's depth below the table at the strict closing target (the station's own
    closing_targets, clipped to the limits) joins the penetration beside the grasp's own."""
    from dexgrasp_system.sim.protocol import load_protocol

    obj = _box_model()
    cfg = load_synthesis_config(batch_size=4, iterations=1)
    g = torch.as_tensor(initial_grasps(obj, 4, cfg, np.random.default_rng(6)), dtype=torch.float32)
    g[:, 9:] = g[:, 9:] + 0.3  # some joints near their upper limits, so that the clip matters
    c = torch.zeros(4, cfg.num_contacts, dtype=torch.long)
    protocol = load_protocol("strict")
    squeeze = protocol.squeeze_rad * protocol.squeeze_mask
    at_grasp = GraspEnergy(obj, cfg, table_z_M=10.0)
    both = GraspEnergy(obj, cfg, table_z_M=10.0, table_closing_rad=squeeze)
    x = at_grasp.norm.normalize(g)
    extra = both(x, c)["pen"] - at_grasp(x, c)["pen"]
    q_goal = torch.as_tensor(protocol.closing_targets(g[:, 9:].double().numpy())[1], dtype=torch.float32)
    R = rot6d_to_matrix(g[:, 3:9])
    z = both._place_hand_points(q_goal, both.kin.forward(q_goal), R, g[:, :3])[..., 2]
    assert torch.allclose(extra, (10.0 - z).sum(1), rtol=1e-4)
    far = GraspEnergy(obj, cfg, table_z_M=-10.0, table_closing_rad=squeeze)  # a table far down: no change
    assert torch.allclose(far(x, c)["pen"], GraspEnergy(obj, cfg)(x, c)["pen"])
    with pytest.raises(ValueError, match="needs a table"):
        GraspEnergy(obj, cfg, table_closing_rad=squeeze)
    with pytest.raises(ValueError, match="16 finite"):
        GraspEnergy(obj, cfg, table_z_M=0.0, table_closing_rad=np.zeros(15))
