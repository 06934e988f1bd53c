"""Physics guidance (planning/physics_guidance.py): CR's energy as a diffusion guidance term. Known answers on a
box's surface cloud, and that switched off it changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from test_planning_cloud_refine import BOX, facing_grasp

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.planning.cloud_refine import CloudRefiner
from dexgrasp_system.planning.physics_guidance import make_physics_guidance
from dexgrasp_system.planning.planner import PlannerConfig


@pytest.fixture(scope="module")
def setup():
    cloud = np.asarray(trimesh.sample.sample_surface(trimesh.creation.box(BOX), 3000, seed=0)[0])
    return CloudRefiner(), GraspNormalizer.from_kinematics(allegro_kinematics()), cloud


def test_it_pushes_a_hand_inside_the_box_out_by_at_most_its_step(setup):
    refiner, norm, cloud = setup
    g = torch.as_tensor(np.stack([facing_grasp(-0.02), facing_grasp(-0.01)]))
    x = norm.normalize(g).float()
    guide = make_physics_guidance(refiner, norm, cloud, lam=1.0, t_max=20, max_step=0.02)
    delta = guide(x, 5)
    assert delta.shape == x.shape and delta.dtype == x.dtype
    assert torch.all(torch.linalg.vector_norm(delta, dim=1) <= 0.02 + 1e-6)
    assert torch.all(delta[:, 0] > 0)  # out along the +x face's normal: the palm faces -x from outside it
    x_step = x.double()
    points, _, normals = refiner.prepare(cloud)  # the subsample and normals the guidance uses (as CR's)
    e = [refiner.energies(norm.denormalize(xx), points, None, None, normals)["total"]
         for xx in (x_step, x_step + delta.double())]
    assert torch.all(e[1] < e[0])


def test_it_is_off_at_lambda_zero_and_on_noisy_steps(setup):
    refiner, norm, cloud = setup
    x = norm.normalize(torch.as_tensor(facing_grasp(-0.02)[None])).float()
    assert torch.equal(make_physics_guidance(refiner, norm, cloud, lam=0.0)(x, 0), torch.zeros_like(x))
    on = make_physics_guidance(refiner, norm, cloud, lam=1.0, t_max=10)
    assert torch.equal(on(x, 10), torch.zeros_like(x)) and torch.equal(on(x, 99), torch.zeros_like(x))
    assert on(x, 9).abs().sum() > 0


def test_bad_numbers_are_refused(setup):
    refiner, norm, cloud = setup
    for kw in ({"lam": -1.0}, {"lam": float("nan")}, {"t_max": -1}, {"t_max": 2.5}, {"max_step": 0.0}):
        with pytest.raises(ValueError, match="physics guidance"):
            make_physics_guidance(refiner, norm, cloud, **kw)
    for kw in ({"pg_lambda": -0.1}, {"pg_t_max": -1}, {"pg_max_step": 0.0}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            PlannerConfig(**kw)
