"""ShapeCompleter, its Chamfer loss and training, the symmetric completion, and CR's use of a hidden surface."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from dexgrasp_system.models.checkpoint import load_checkpoint
from dexgrasp_system.models.completion import ShapeCompleter, ShapeCompleterConfig, chamfer_distance
from dexgrasp_system.perception.complete import symmetric_completion_O
from dexgrasp_system.perception.views import render_views
from dexgrasp_system.train.completion import train_completion
from dexgrasp_system.train.config import TrainConfig

torch.set_num_threads(1)


def _reference_chamfer(a: np.ndarray, b: np.ndarray) -> float:
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)  # brute force, numpy
    return 0.5 * (d.min(1).mean() + d.min(0).mean())


def test_chamfer_matches_a_brute_force_reference_and_is_zero_on_itself():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 40, 3)), rng.normal(size=(3, 55, 3))
    got = chamfer_distance(torch.as_tensor(a), torch.as_tensor(b)).numpy()
    np.testing.assert_allclose(got, [_reference_chamfer(x, y) for x, y in zip(a, b, strict=True)], rtol=1e-9)
    assert float(chamfer_distance(torch.as_tensor(a), torch.as_tensor(a)).max()) == 0.0
    shifted = chamfer_distance(torch.as_tensor(a), torch.as_tensor(a + [0.0, 0.0, 0.01]))  # every point 1 cm off
    np.testing.assert_allclose(shifted.numpy(), 0.01, atol=1e-2 * 0.01 + 1e-9, rtol=0.3)
    with pytest.raises(ValueError, match=r"\(B, P, 3\)"):
        chamfer_distance(torch.zeros(2, 5, 3), torch.zeros(3, 5, 3))


def test_chamfer_gradient_moves_points_onto_the_target():
    target = torch.zeros(1, 1, 3)
    a = torch.tensor([[[0.03, 0.0, 0.0]]], requires_grad=True)
    chamfer_distance(a, target).sum().backward()
    assert a.grad[0, 0, 0] > 0 and torch.allclose(a.grad[0, 0, 1:], torch.zeros(2))  # downhill is toward it


def test_config_and_input_checks():
    for bad in (dict(num_points=0), dict(hidden=True), dict(scale_m=0.0), dict(num_bps=2.5)):
        with pytest.raises(ValueError, match="ShapeCompleterConfig"):
            ShapeCompleterConfig(**bad)
    m = ShapeCompleter(ShapeCompleterConfig(num_bps=16, hidden=8, latent=8, decoder_hidden=8, num_points=10))
    assert m(torch.rand(4, 16)).shape == (4, 10, 3)
    with pytest.raises(ValueError, match=r"\(B, 16\)"):
        m(torch.rand(4, 17))


class _HalfSpheres:
    """Objects = spheres of different radii; each view sees the half facing the camera (-z of O, O at the
    visible centroid as in perception/views), the complete cloud is the whole sphere in that O."""

    content_hash = "half-spheres"

    def __init__(self, num_objects: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.radii = {f"s{i:02d}": r for i, r in enumerate(rng.uniform(0.03, 0.09, num_objects))}
        d = rng.standard_normal((400, 3))
        self.unit = d / np.linalg.norm(d, axis=1, keepdims=True)

    @property
    def object_names(self):
        return list(self.radii)

    def object_grasps(self, key):
        return dataclasses.make_dataclass("G", ["X_MC"])(np.tile(np.eye(4), (1, 1, 1)))

    def _sphere_in_O(self, key):
        p = self.radii[key] * self.unit
        front = p[p[:, 2] < 0]
        return p - front.mean(0), front - front.mean(0)

    def cloud(self, key, view):
        return self._sphere_in_O(key)[1].astype(np.float32), np.eye(4)

    def complete_cloud(self, key, view):
        return self._sphere_in_O(key)[0].astype(np.float32)


def test_training_learns_the_hidden_half_and_checkpoints_with_provenance(tmp_path):
    src = _HalfSpheres(24)
    cfg = TrainConfig(model="completion", out=tmp_path / "w", runs=tmp_path / "runs", steps=300, batch_size=16,
                      lr=3e-3, lr_schedule="cosine", val_fraction=0.25, val_every=100, save_every=100,
                      bps_points=64, progress=False, tensorboard=False)
    mc = ShapeCompleterConfig(num_bps=64, hidden=64, latent=32, decoder_hidden=128, num_points=200)
    path, steps, metrics, losses, model = train_completion(cfg, src, "test", "abc", src.content_hash, mc)
    assert steps == 300 and path.is_file()
    # The reference: the visible half alone (what CR had before) against the held-out spheres' whole surface.
    val = [n for n in src.object_names if n in load_checkpoint(path).provenance["dataset"]["val_objects"]]
    partial = np.mean([_reference_chamfer(src.cloud(n, 0)[0], src.complete_cloud(n, 0)) for n in val])
    assert metrics["val_chamfer_m"] < 0.6 * partial
    ck = load_checkpoint(path, family="completion")
    assert ck.provenance["steps"] == 300 and ck.provenance["dataset_hash"] == "half-spheres"
    assert ck.bps is not None and ck.bps.num_points == 64
    # Resume continues from the checkpoint's step to the new total.
    more = dataclasses.replace(cfg, steps=350, resume=True)
    assert train_completion(more, src, "test", "abc", src.content_hash)[1] == 350
    with pytest.raises(FileNotFoundError, match="--resume"):
        train_completion(dataclasses.replace(more, out=tmp_path / "none"), src, "t", "abc", None)


def test_symmetric_completion_recovers_a_spheres_far_side():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    view = render_views(mesh.vertices, mesh.faces, num_views=1, seed=3)[0]
    full = (mesh.sample(3000, return_index=False) - view.X_MO[:3, 3]) @ view.X_MO[:3, :3]
    X_OC = np.linalg.inv(view.X_MO) @ view.X_MC
    done = symmetric_completion_O(view.p_OP, X_OC[:3, 3])
    assert done.shape == (2 * len(view.p_OP), 3)
    assert _reference_chamfer(done[::8], full[::4]) < 0.75 * _reference_chamfer(view.p_OP[::4], full[::4])
    centre_O = (np.zeros(3) - view.X_MO[:3, 3]) @ view.X_MO[:3, :3]  # the sphere's centre (M's origin) in O
    assert np.linalg.norm(centre_O) > 0.02  # the visible centroid is well in front of the centre ...
    assert np.linalg.norm(0.5 * (done[0] + done[len(view.p_OP)]) - centre_O) < 0.008  # ... the estimate is not
    with pytest.raises(ValueError, match="finite"):
        symmetric_completion_O(np.full((5, 3), np.nan), [0, 0, -1])
    with pytest.raises(ValueError, match="camera"):
        symmetric_completion_O(view.p_OP, [0, 0, 0])


def test_cr_keeps_the_hand_out_of_a_given_hidden_surface():
    """A hand whose palm sits inside a box's unseen back half: against the visible face alone CR sees no
    penetration there; given the hidden points it does, and pushes the hand out."""
    from dexgrasp_system.planning.cloud_refine import CloudRefiner, load_cloud_refine_config

    box = trimesh.creation.box((0.06, 0.06, 0.06))
    pts = box.sample(4000, return_index=False)
    visible, hidden = pts[pts[:, 2] < -0.029], pts[pts[:, 2] >= -0.029][::4]
    cr = CloudRefiner(dataclasses.replace(load_cloud_refine_config(), w_contact=0.0, w_prox=0.0))
    g = torch.zeros(1, 25, dtype=torch.float64)
    g[0, 3], g[0, 7] = 1.0, 1.0  # R = I: the hand at the box's centre, inside the unseen half
    g[0, :3] = torch.tensor([0.0, 0.0, 0.02])
    pen_visible = cr.energies(g, torch.as_tensor(visible), None)["pen"]
    pen_hidden = cr.energies(g, torch.as_tensor(np.concatenate([visible, hidden])), None)["pen"]
    assert float(pen_hidden) > float(pen_visible) + 1e-3
    res = cr.refine(g.numpy(), visible, None, hidden)
    assert float(res.after["pen"][0]) < 0.5 * float(res.before["pen"][0])
    with pytest.raises(ValueError, match="finite"):
        cr.refine(g.numpy(), visible, None, np.full((3, 3), np.inf))
