"""The grasp-trial simulator: protocols, sanity cases with known answers, determinism, metrics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
import yaml

from dexgrasp_system.objects.model import ObjectModel, ObjectSpec
from dexgrasp_system.sim import metrics
from dexgrasp_system.sim.penetration import PenetrationQuery
from dexgrasp_system.sim.protocol import PROTOCOL_DIR, load_protocol
from dexgrasp_system.sim.sanity import close_until_contact, palm_facing_pose
from dexgrasp_system.sim.trial import GraspTrialSimulator


def _model(mesh, mass, name):
    """An ObjectModel straight from trimesh (independent of the object library)."""
    mesh.apply_translation(-mesh.center_mass)
    return ObjectModel(ObjectSpec(name, name), mesh, [np.asarray(mesh.vertices)], mass,
                       mesh.moment_inertia * (mass / mesh.mass))


@pytest.fixture(scope="module", params=["box", "cylinder"])
def case(request):
    """An object, its simulators, and the reference grasps of the sanity cases (in M)."""
    if request.param == "box":
        obj, half = _model(trimesh.creation.box([0.05, 0.07, 0.12]), 0.2, "box"), 0.025
    else:
        obj, half = _model(trimesh.creation.cylinder(0.03, 0.12, sections=32), 0.2, "cylinder"), 0.03
    query = PenetrationQuery(obj.mesh)
    q_open = np.zeros(16)
    q_open[12] = 0.3
    enclose = close_until_contact(query, palm_facing_pose([-half, 0, 0], [1, 0, 0], [0, 0, 1], 0.015), q_open)
    far = enclose.copy()
    far[0] -= 0.10  # the same hand, 10 cm further back along the approach
    buried = enclose.copy()
    buried[0] += 0.03  # the palm 3 cm inside the object
    pinch = close_until_contact(query, palm_facing_pose([-half, 0, 0], [1, 0, 0], [0, 0, 1], 0.04), q_open,
                                fingers=("index",))
    sims = {name: GraspTrialSimulator(obj, name) for name in ("strict", "dexdiffuser")}
    return dict(obj=obj, sims=sims, query=query, grasps=np.stack([enclose, far, buried, pinch]))


def test_enclosing_grasp_succeeds_under_both_protocols(case):
    for name, sim in case["sims"].items():
        r = sim.run(case["grasps"][:1])
        assert r.success[0], f"{name}: {r.failure[0]}"
        assert np.nanmax(r.displacement_m) < 0.01
        # the thumb and fingers both closed onto the object
        assert case["grasps"][0, 9 + 12] > 0.3 and case["grasps"][0, 9 + 1] > 0.3


def test_hand_10cm_away_fails_under_both_protocols(case):
    for sim in case["sims"].values():
        r = sim.run(case["grasps"][1:2])
        assert not r.success[0] and r.failure[0] == "+x"  # pushed away from the hand at the first push


def test_buried_palm_is_caught_by_the_penetration_cap_under_strict(case):
    r = case["sims"]["strict"].run(case["grasps"][2:3])
    assert r.initial_penetration_m[0] > 0.015
    assert not r.success[0] and r.failure[0] == "penetration"
    assert r.sim_time_s[0] == 0  # not simulated at all


def test_one_finger_pinch_fails_strict(case):
    r = case["sims"]["strict"].run(case["grasps"][3:4])
    assert not r.success[0]


def test_trials_are_deterministic_and_independent_of_order(case):
    sim = case["sims"]["strict"]
    a = sim.run(case["grasps"])
    b = sim.run(case["grasps"][::-1])
    assert list(a.success) == list(b.success[::-1]) and a.failure == b.failure[::-1]
    assert np.array_equal(a.displacement_m, b.displacement_m[::-1], equal_nan=True)


def test_results_do_not_depend_on_the_number_of_ray_workers(case):
    if case["obj"].spec.name != "box":
        pytest.skip("one object is enough to check the Ray path")
    from dexgrasp_system.sim.parallel import simulate_grasps

    g = np.concatenate([case["grasps"]] * 2)
    one = simulate_grasps(case["obj"], g, "dexdiffuser", num_workers=1)
    two = simulate_grasps(case["obj"], g, "dexdiffuser", num_workers=2, chunk_size=3)
    assert list(one.success) == list(two.success) and one.failure == two.failure
    assert np.array_equal(one.displacement_m, two.displacement_m, equal_nan=True)
    with pytest.raises(ValueError, match="no grasps"):
        simulate_grasps(case["obj"], np.zeros((0, 25)), "strict")


def test_bad_grasps_are_rejected_before_simulating(case):
    sim = case["sims"]["strict"]
    with pytest.raises(ValueError, match="NaN"):
        sim.run(np.full((1, 25), np.nan))
    with pytest.raises(ValueError, match=r"shape \(B, 25\)"):
        sim.run(np.zeros((2, 9)))


def test_protocols_load_validate_and_report_unknown_keys(tmp_path):
    for name in ("strict", "dexdiffuser"):
        p = load_protocol(name)
        assert p.name == name and p.version >= 1 and p.max_displacement_m == pytest.approx(0.02)
    strict, dexd = load_protocol("strict"), load_protocol("dexdiffuser")
    assert strict.friction == 1.0 and strict.disturbance_magnitude == pytest.approx(9.81)
    assert dexd.friction == 10.0 and dexd.disturbance_magnitude == pytest.approx(0.6 * 5000)
    assert dexd.squeeze_rad == pytest.approx(0.2) and dexd.linear_damping_per_s == 10
    with pytest.raises(ValueError, match="unknown protocol"):
        load_protocol("lenient")
    raw = yaml.safe_load((PROTOCOL_DIR / "strict.yaml").read_text())
    raw["surprise"] = 1
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="unknown keys"):
        load_protocol(tmp_path / "p.yaml")
    with pytest.raises(ValueError, match="time_step"):
        dataclasses.replace(strict, time_step=0.0)
    with pytest.raises(ValueError, match="directions"):
        dataclasses.replace(strict, directions=("+w",))


def test_penetration_query_measures_known_depths():
    obj = _model(trimesh.creation.box([0.1, 0.1, 0.1]), 0.5, "cube")
    query = PenetrationQuery(obj.mesh)
    assert query.signed_distance_M(np.array([[0.0, 0, 0]]))[0] == pytest.approx(-0.05, abs=1e-6)
    X = palm_facing_pose([-0.05, 0, 0], [1, 0, 0], [0, 0, 1], 0.02)
    g = np.concatenate([X[:3, 3], X[:3, 0], X[:3, 1], np.zeros(16)])
    deeper = g.copy()
    deeper[0] += 0.03  # the palm face now 1 cm inside the cube
    d = query.penetration_m(np.stack([g, deeper]))
    assert d[0] < 0.005 and 0.009 < d[1] < 0.02


def test_metrics_on_inputs_with_known_answers():
    assert metrics.success_rate([True, False, True, True]) == 0.75
    assert np.isnan(metrics.success_rate([]))
    assert metrics.mean_max_penetration_cm([0.01, 0.03]) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        metrics.mean_max_penetration_cm([-0.01])
    lo, hi = np.zeros(2), np.ones(2)
    uniform = np.stack([(np.arange(1000) + 0.5) / 1000] * 2, axis=1)  # 10 per bin
    assert metrics.joint_entropy_bits(uniform, lo, hi) == pytest.approx([np.log2(100)] * 2)
    constant = np.full((50, 2), 0.3)
    assert metrics.joint_entropy_bits(constant, lo, hi) == pytest.approx([0.0, 0.0])
    two = np.array([[0.1, 0.1], [0.9, 0.1]] * 10)  # joint 0 in two bins, joint 1 in one
    mean, std = metrics.diversity(two, lo, hi)
    assert mean == pytest.approx(0.5) and std == pytest.approx(0.5)
    assert metrics.per_object_joint_std([np.array([[0.0, 0.0], [2.0, 2.0]]), np.zeros((1, 2))]) == pytest.approx(1.0)
