"""The hand-object contact material of a grasp-trial protocol, shared by the grasp trial and the station.

A protocol (sim/protocols/*.yaml) fixes the point-contact stiffness, the Hunt-Crossley dissipation and
the Coulomb friction of the hand's and the object's surfaces. The grasp trial (sim/trial.py) simulates
its grasps with them, and the station (station/sim_station.py, ``Scenario.contact_protocol``) gives its
hand and object the same, so that a grasp is simulated alike in both.

Without it the station's contacts took Drake's defaults (a stiffness and a dissipation that Drake
estimates from the plant's masses and its penetration allowance), so the station judged a physics other
than the one that labelled the grasps. On the oracle's 45 station trials (bench_results/
station_contactB.md, station_contactC.md) the defaults hold more of them (82.2 % against 75.6 %); the
station keeps the trial's material all the same, so that the execution ceiling measures the execution
and not a kinder contact model.
"""

from __future__ import annotations

from pydrake.geometry import AddContactMaterial, ProximityProperties, RoleAssign
from pydrake.multibody.plant import CoulombFriction

from dexgrasp_system.sim.protocol import Protocol


def contact_properties(protocol: Protocol) -> ProximityProperties:
    """Proximity properties with the protocol's point stiffness, dissipation and friction."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=protocol.hunt_crossley_dissipation,
                       point_stiffness=protocol.point_contact_stiffness,
                       friction=CoulombFriction(protocol.friction, protocol.friction), properties=props)
    return props


def assign_contact(plant, scene_graph, bodies, props: ProximityProperties) -> int:
    """Replaces the proximity properties of every collision geometry of ``bodies`` (Body objects) with
    ``props``. Call before the plant's Context is made. Returns the number of geometries changed."""
    n = 0
    for body in bodies:
        for gid in plant.GetCollisionGeometriesForBody(body):
            scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)
            n += 1
    return n
