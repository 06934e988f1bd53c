"""Our robot models: they parse, match the published tables, and hold a pose in simulation."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from dexgrasp_system import paths, robot_models
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES

# shared/FACTS.md section 1 (franka_description, franka_ros joint_limits.yaml): lower, upper, effort, velocity.
PANDA_FACTS = {
    "panda_joint1": (-2.8973, 2.8973, 87, 2.175),
    "panda_joint2": (-1.7628, 1.7628, 87, 2.175),
    "panda_joint3": (-2.8973, 2.8973, 87, 2.175),
    "panda_joint4": (-3.0718, -0.0698, 87, 2.175),
    "panda_joint5": (-2.8973, 2.8973, 12, 2.61),
    "panda_joint6": (-0.0175, 3.7525, 12, 2.61),
    "panda_joint7": (-2.8973, 2.8973, 12, 2.61),
}
PANDA_MASSES = (2.92, 2.74, 2.74, 2.38, 2.38, 2.74, 1.55, 0.54)
PANDA_REFLECTED = (0.606, 0.606, 0.462, 0.462, 0.206, 0.206, 0.206)
# shared/FACTS.md section 2: Allegro v4 right joint limits (rad).
_F = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
ALLEGRO_FACTS = {f"joint_{4 * f + k}": _F[k] for f in range(3) for k in range(4)}
ALLEGRO_FACTS.update({"joint_12": (0.263, 1.396), "joint_13": (-0.105, 1.163),
                      "joint_14": (-0.189, 1.644), "joint_15": (-0.162, 1.719)})


@pytest.mark.parametrize("path", [paths.PANDA_URDF, paths.ALLEGRO_URDF, paths.MOUNT_URDF, paths.TABLE_SDF])
def test_every_model_file_parses_in_drake(path):
    plant = MultibodyPlant(0.0)
    robot_models.make_parser(plant).AddModels(str(path))
    plant.Finalize()
    assert plant.num_bodies() > 1


def test_assembled_robot_has_7_plus_16_actuated_joints(robot_plant):
    _, plant, _, inst = robot_plant
    assert plant.num_actuated_dofs(inst.panda) == 7
    assert plant.num_actuated_dofs(inst.allegro) == 16
    assert plant.num_positions() == 23  # everything else is welded


def test_panda_limits_efforts_velocities_match_facts(robot_plant):
    _, plant, _, _ = robot_plant
    for name, (lo, hi, effort, vel) in PANDA_FACTS.items():
        j = plant.GetJointByName(name)
        assert j.position_lower_limits()[0] == pytest.approx(lo, abs=1e-9), name
        assert j.position_upper_limits()[0] == pytest.approx(hi, abs=1e-9), name
        assert j.velocity_upper_limits()[0] == pytest.approx(vel, abs=1e-9), name
        assert plant.GetJointActuatorByName(f"{name}_actuator").effort_limit() == pytest.approx(effort)


def test_allegro_limits_match_facts(robot_plant):
    _, plant, _, inst = robot_plant
    assert set(ALLEGRO_FACTS) == set(ALLEGRO_JOINT_NAMES)
    for name, (lo, hi) in ALLEGRO_FACTS.items():
        j = plant.GetJointByName(name, inst.allegro)
        assert (j.position_lower_limits()[0], j.position_upper_limits()[0]) == pytest.approx((lo, hi), abs=1e-9)
        assert j.velocity_upper_limits()[0] == pytest.approx(7.0)


def test_masses_and_reflected_inertia_match_facts(robot_plant):
    _, plant, _, inst = robot_plant
    ctx = plant.CreateDefaultContext()
    for i, m in enumerate(PANDA_MASSES):
        assert plant.GetBodyByName(f"panda_link{i}").default_mass() == pytest.approx(m)
    assert plant.CalcTotalMass(ctx, [inst.allegro]) == pytest.approx(0.955, abs=1e-3)
    assert plant.GetBodyByName("palm_link").default_mass() == pytest.approx(0.4154)
    for i, refl in enumerate(PANDA_REFLECTED):
        assert plant.GetJointActuatorByName(f"panda_joint{i + 1}_actuator").default_reflected_inertia() == \
            pytest.approx(refl, rel=1e-6)
    hand_refl = plant.GetJointActuatorByName("joint_5_actuator").default_reflected_inertia()
    assert hand_refl == pytest.approx(369**2 * 1e-6, rel=1e-9)  # FACTS: about 0.136 kg m^2


def _geometries(plant, scene_graph, body_names, instance=None):
    ids = []
    for name in body_names:
        body = plant.GetBodyByName(name, instance) if instance is not None else plant.GetBodyByName(name)
        ids += plant.GetCollisionGeometriesForBody(body)
    return ids


def test_hand_collisions_filtered_against_wrist_links_6_to_8_only(robot_plant):
    diagram, plant, scene_graph, inst = robot_plant
    inspector = scene_graph.model_inspector()
    hand = _geometries(plant, scene_graph, ["palm_link", "link_15_tip", "link_3_tip"], inst.allegro)
    hand += _geometries(plant, scene_graph, ["allegro_mount"])
    wrist = _geometries(plant, scene_graph, ["panda_link6", "panda_link7"])
    forearm = _geometries(plant, scene_graph, ["panda_link4", "panda_link5"])
    assert hand and wrist and forearm
    assert all(inspector.CollisionFiltered(h, w) for h in hand for w in wrist)
    assert not any(inspector.CollisionFiltered(h, f) for h in hand for f in forearm)
    # The fingertips still collide with each other (the hand is not filtered against itself).
    tips = _geometries(plant, scene_graph, ["link_3_tip", "link_15_tip"], inst.allegro)
    assert not inspector.CollisionFiltered(tips[0], tips[1])


def test_mount_gives_documented_flange_to_hand_transform(robot_plant):
    from pydrake.math import RollPitchYaw

    _, plant, _, _ = robot_plant
    ctx = plant.CreateDefaultContext()
    X_8H = plant.CalcRelativeTransform(ctx, plant.GetFrameByName("panda_link8"), plant.GetFrameByName("hand_root"))
    expected = RigidTransform(RollPitchYaw(0, 0, -np.pi / 4), [0, 0, 0.02])
    assert X_8H.IsNearlyEqualTo(expected, 1e-12)


def test_hand_only_model_is_free_or_welded():
    free = MultibodyPlant(0.0)
    robot_models.add_hand(free)
    free.Finalize()
    assert free.num_positions() == 7 + 16 and free.HasUniqueFloatingBaseBody(free.GetModelInstanceByName("allegro"))
    welded = MultibodyPlant(0.0)
    robot_models.add_hand(welded, RigidTransform([0.1, 0, 0.2]))
    welded.Finalize()
    assert welded.num_positions() == 16


def _random_panda_q(rng, n):
    lo = np.array([v[0] for v in PANDA_FACTS.values()])
    hi = np.array([v[1] for v in PANDA_FACTS.values()])
    return rng.uniform(lo, hi, size=(n, 7))


def test_panda_fk_matches_independent_dh_model(robot_plant, rng):
    """Ours (URDF via Drake) against roboticstoolbox-python's modified-DH Panda, frame by frame."""
    rtb = pytest.importorskip("roboticstoolbox")
    from spatialmath import SE3

    dh = rtb.models.DH.Panda()
    dh.tool = SE3()  # compare at the flange, panda_link8
    _, plant, _, _ = robot_plant
    ctx = plant.CreateDefaultContext()
    idx = robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)
    base = plant.GetFrameByName("panda_link0")
    worst_p = worst_r = 0.0
    for q in _random_panda_q(rng, 100):
        qf = plant.GetPositions(ctx)
        qf[idx] = q
        plant.SetPositions(ctx, qf)
        # DH frame i (1..6) is panda_link{i}; the DH model's last frame already carries d7 = 0.107 m,
        # so it is the flange panda_link8, and fkine() returns the same flange pose.
        frames = dh.fkine_all(q)
        pairs = [(f"panda_link{i}", np.asarray(frames[i].A)) for i in range(1, 7)]
        pairs += [("panda_link8", np.asarray(frames[7].A)), ("panda_link8", np.asarray(dh.fkine(q).A))]
        for link, X_ref in pairs:
            X_ours = plant.CalcRelativeTransform(ctx, base, plant.GetFrameByName(link)).GetAsMatrix4()
            worst_p = max(worst_p, np.linalg.norm(X_ours[:3, 3] - X_ref[:3, 3]))
            R_err = X_ours[:3, :3].T @ X_ref[:3, :3]
            worst_r = max(worst_r, np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1)))
    print(f"Panda FK vs roboticstoolbox DH: max position error {worst_p:.3e} m, rotation {worst_r:.3e} rad")
    assert worst_p < 1e-3 and worst_r < 1e-3


def test_gains_file_rejects_bad_entries(tmp_path):
    bad = tmp_path / "gains.yaml"
    bad.write_text("panda:\n  kp: {panda_joint1: 1.0}\n")
    with pytest.raises(ValueError, match="exactly the keys kp and kd"):
        robot_models.load_gains(bad)
    bad.write_text("panda:\n  kp: {panda_joint1: -1.0}\n  kd: {panda_joint1: 1.0}\n")
    with pytest.raises(ValueError, match="kp > 0"):
        robot_models.load_gains(bad)
    with pytest.raises(FileNotFoundError, match="gains"):
        robot_models.load_gains(tmp_path / "missing.yaml")
    plant = MultibodyPlant(0.001)
    inst = robot_models.add_robot(plant)
    with pytest.raises(ValueError, match="missing on one side"):
        robot_models.apply_pd_gains(plant, inst.panda, {"panda_joint1": (1.0, 1.0)})
