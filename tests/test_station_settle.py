"""The station starts a library object where it rests on the table (station/settle.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import Simulator

from dexgrasp_system.objects import build_object, find_object
from dexgrasp_system.station import settle
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.sim_station import make_sim_station
from dexgrasp_system.station.trial_runner import TrialSpec, apply_object


def _config():
    s = load_scenario()
    return MultibodyPlantConfig(time_step=s.time_step, contact_model=s.contact_model,
                                discrete_contact_approximation=s.discrete_contact_approximation,
                                sap_near_rigid_threshold=s.sap_near_rigid_threshold)


def _standing(model, z_above=0.0, yaw_deg=30.0):
    return RigidTransform(RollPitchYaw(0, 0, np.radians(yaw_deg)), [0.5, 0.1, z_above - model.mesh.bounds[0][2]])


def test_the_toy_plane_starts_at_rest_in_the_station():
    """Stood on its lowest point, toy_plane tips onto its wheels by itself (5 deg in the first 3 s, before
    the fix); started where it rests, it stays there while the arm holds still."""
    scenario = load_scenario()
    apply_object(scenario, TrialSpec(object="toy_plane", yaw_deg=72.0))
    station = make_sim_station(scenario)
    sim = Simulator(station.diagram)
    ctx = sim.get_mutable_context()
    plant = station.plant
    pc = plant.GetMyContextFromRoot(ctx)
    for prefix, instance in (("panda", station.instances.panda), ("allegro", station.instances.allegro)):
        station.diagram.GetInputPort(f"{prefix}.position_commanded").FixValue(ctx, plant.GetPositions(pc, instance))
    body = plant.GetBodyByName(scenario.object.name, station.object_instance)
    X0 = plant.EvalBodyPoseInWorld(pc, body)
    assert np.allclose(X0.GetAsMatrix4(), plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4())
    sim.AdvanceTo(3.0)
    X = plant.EvalBodyPoseInWorld(pc, body)
    assert np.linalg.norm(X.translation() - X0.translation()) < 0.002
    assert np.degrees((X0.rotation().inverse() @ X.rotation()).ToAngleAxis().angle()) < 1.0


def test_a_box_standing_on_its_base_stays_and_a_dropped_one_lands_on_the_table():
    model = build_object(find_object("sugar_box"))
    X = _standing(model)
    rest = settle.settled_pose(model, X, _config())
    assert np.linalg.norm(rest.translation() - X.translation()) < 0.002  # it was at rest already
    assert np.degrees((X.rotation().inverse() @ rest.rotation()).ToAngleAxis().angle()) < 1.0
    dropped = settle.settled_pose(model, _standing(model, z_above=0.03), _config())
    assert dropped.translation()[2] == pytest.approx(X.translation()[2], abs=0.002)  # on the plane z = 0


def test_an_object_still_moving_when_the_settling_ends_is_an_error(monkeypatch):
    model = build_object(find_object("sugar_box"))
    monkeypatch.setattr(settle, "SETTLE_S", 0.05)  # released 1 m up, it is still falling then
    with pytest.raises(RuntimeError, match="does not come to rest on the table"):
        settle.settled_pose(model, _standing(model, z_above=1.0), _config())


def test_the_resting_up_vector_is_the_stations_table_normal_at_any_yaw_and_the_cli_prints_it(capsys):
    """toy_plane rests tipped: the table's normal in M from resting_up_M (yaw 0) is the station's at yaw 144
    too, and at that normal the mesh's hull touches the table at 3 or more points (it rests, it does not
    balance on one); an upright box rests on its base."""
    up = settle.resting_up_M("toy_plane")
    assert np.linalg.norm(up) == pytest.approx(1.0) and 3.0 < np.degrees(np.arccos(up[2])) < 8.0
    scenario = load_scenario()
    apply_object(scenario, TrialSpec(object="toy_plane", yaw_deg=144.0))
    station = make_sim_station(scenario)
    X_WM = station.plant.GetDefaultFloatingBaseBodyPose(station.plant.GetBodyByName(scenario.object.name,
                                                                                    station.object_instance))
    up_144 = X_WM.rotation().inverse().multiply([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(up @ up_144, -1, 1))) < 0.5
    hull = build_object(find_object("toy_plane")).mesh.convex_hull.vertices @ up
    assert (hull < hull.min() + 0.002).sum() >= 3
    assert np.degrees(np.arccos(settle.resting_up_M("sugar_box")[2])) < 1.0
    assert settle.main(["toy_plane"]) == 0
    out = capsys.readouterr().out
    printed = out.split("--table-up-M ")[1].split()[0]
    np.testing.assert_allclose([float(v) for v in printed.split(",")], up, atol=1e-4)
    assert float(out.split("rests ")[1].split()[0]) == pytest.approx(np.degrees(np.arccos(up[2])), abs=0.02)
    assert settle.main(["no_such_object"]) == 1 and "no object named" in capsys.readouterr().err
