"""UniDexGrasp's test-time adaptation (planning/tta.py) and its planner methods, on a tiny untrained model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.unidex_parts import random_rotations
from dexgrasp_system.models.unidexgrasp import UniDexGrasp
from dexgrasp_system.planning.tta import TestTimeAdaptation, load_tta_config


@pytest.fixture(scope="module")
def model(tiny_unidex_config) -> UniDexGrasp:
    torch.manual_seed(0)
    return UniDexGrasp(tiny_unidex_config).eval()


@pytest.fixture(scope="module")
def sphere() -> torch.Tensor:
    d = torch.randn(600, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    return 0.04 * d / d.norm(dim=1, keepdim=True)  # a 4 cm ball's surface in U


def _grasps(n: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    lo, hi = allegro_kinematics().limits(dtype=torch.float64)
    R = random_rotations(n, gen, torch.float64)
    t = 0.05 * torch.randn(n, 3, generator=gen, dtype=torch.float64)
    q = lo + (hi - lo) * torch.rand(n, 16, generator=gen, dtype=torch.float64)
    return torch.cat([t, R[..., 0], R[..., 1], q], 1)


def test_tta_lowers_its_own_energy_and_keeps_grasps_valid(model, sphere):
    g0 = _grasps(12, seed=2)
    res = TestTimeAdaptation(model).adapt(g0, sphere)
    before, after = res.before["total"], res.after["total"]
    assert float(before[res.before["pen"] > 0].numel()) >= 3  # the case has penetrating hands to fix
    assert (after <= before + 1e-9).all() and float(after.mean()) < 0.8 * float(before.mean())
    assert float(res.after["pen"].sum()) < 0.5 * float(res.before["pen"].sum())
    lo, hi = allegro_kinematics().limits(dtype=torch.float64)
    assert ((res.grasps_U[:, 9:] >= lo) & (res.grasps_U[:, 9:] <= hi)).all()
    R = rot6d_to_matrix(res.grasps_U[:, 3:9])
    assert torch.allclose(torch.cat([R[..., 0], R[..., 1]], -1), res.grasps_U[:, 3:9], atol=1e-9)


def test_tta_with_no_steps_changes_nothing_and_bad_input_is_refused(model, sphere):
    g0 = _grasps(3, seed=4)
    lo, hi = allegro_kinematics().limits(dtype=torch.float64)
    g0[:, 9:] = torch.minimum(torch.maximum(g0[:, 9:], lo), hi)
    still = TestTimeAdaptation(model, load_tta_config(steps=0)).adapt(g0, sphere)
    assert torch.allclose(still.grasps_U, g0, atol=1e-12)
    bad = g0.clone()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        TestTimeAdaptation(model).adapt(bad, sphere)
    with pytest.raises(ValueError, match="steps"):
        load_tta_config(steps=-1)
    with pytest.raises(ValueError, match="unknown"):
        load_tta_config(learning_rate=1.0)


def test_unidexgrasp_plans_on_a_complete_cloud_and_is_translation_equivariant(model, sphere):
    from dexgrasp_system.grasp.representation import GraspNormalizer
    from dexgrasp_system.models.bps import BpsBasis
    from dexgrasp_system.planning.planner import UNIDEX_METHODS, GraspPlanner, parse_method

    planner = GraspPlanner(unidexgrasp=model, bps=BpsBasis.make(64, 0.2, 0),
                           normalizer=GraspNormalizer.from_kinematics(allegro_kinematics()))
    assert planner.available_methods() == UNIDEX_METHODS  # no evaluator needed
    assert dataclasses.astuple(parse_method("unidexgrasp-tta"))[1:] == ("unidexgrasp", False, "none", "ddpm", False,
                                                                       True, False)
    cloud = sphere.numpy().astype(np.float32)
    shift = np.array([0.07, -0.03, 0.02], np.float32)  # off O's origin, as a complete cloud is
    for method in UNIDEX_METHODS:
        a = planner.plan(cloud, 8, method, seed=5)
        b = planner.plan(cloud + shift, 8, method, seed=5)
        assert a.grasps_O.shape == (8, 25) and np.isfinite(a.grasps_O).all()
        assert a.scores[0] == pytest.approx(1.0) and np.all(np.diff(a.scores) <= 0) and (a.scores > 0).all()
        assert np.allclose(b.grasps_O[:, :3], a.grasps_O[:, :3] + shift, atol=2e-5)
        assert np.allclose(b.grasps_O[:, 3:], a.grasps_O[:, 3:], atol=2e-5)
        lo, hi = planner.normalizer.q_lower, planner.normalizer.q_upper
        assert ((a.grasps_O[:, 9:] >= lo - 1e-9) & (a.grasps_O[:, 9:] <= hi + 1e-9)).all()
    plain, tta = planner.plan(cloud, 8, "unidexgrasp", 5), planner.plan(cloud, 8, "unidexgrasp-tta", 5)
    assert not np.allclose(plain.grasps_O, tta.grasps_O)  # the adaptation moved them
    with pytest.raises(ValueError, match="NaN"):
        planner.plan(np.full((100, 3), np.nan, np.float32), 4, "unidexgrasp")
    with pytest.raises(ValueError, match="needs the sampler"):
        planner.plan(cloud, 4, "dexs-bps")


def test_the_station_refuses_unidexgrasp_without_a_complete_cloud_and_the_flag_elsewhere():
    from dexgrasp_system.station.trial_runner import TrialSetupError, TrialSpec, run_trial

    with pytest.raises(TrialSetupError, match="--complete-cloud"):
        run_trial(TrialSpec(method="unidexgrasp"))
    with pytest.raises(TrialSetupError, match="simulation only and for the methods"):
        run_trial(TrialSpec(method="dexs-bps", complete_cloud=True))
    with pytest.raises(TrialSetupError, match="hardware path"):
        run_trial(TrialSpec(station="stations/hardware.yaml", with_emulator=True, method="unidexgrasp-tta",
                            complete_cloud=True))
