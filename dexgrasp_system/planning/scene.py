"""The collision scene of the grasp IK: robot + table + the object's convex pieces welded at X_WM.

Two diagram contexts share one plant and differ only in their collision filters:
  * grasp context:    hand vs object filtered (the fingers and palm are meant to touch it); arm (Panda
                      links and mount) vs table/object, hand vs table and arm vs hand stay checked.
  * pregrasp context: nothing extra filtered; the open hand must clear the object too.
In both, pairs inside hand + mount are filtered: the hand joints are fixed by the grasp (or the documented
open pose), so the distances between its links and to the flange mount it is welded to are the grasp
generator's business, not the arm IK's (hand/mount vs the wrist links panda_link6..8 are already filtered
by the model directives).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, Convex, GeometrySet, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.tree import ModelInstanceIndex, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system import robot_models
from dexgrasp_system.drake_release import add_plant_and_scene_graph
from dexgrasp_system.objects.model import ObjectModel

OBJECT_INSTANCE_NAME = "ik_object"


@dataclass
class IkScene:
    diagram: object
    plant: object
    scene_graph: object
    instances: robot_models.RobotInstances
    object_instance: ModelInstanceIndex
    grasp_context: object  # diagram context, hand-object pairs filtered
    pregrasp_context: object  # diagram context, all robot-world pairs checked

    def plant_context(self, diagram_context):
        return self.plant.GetMyMutableContextFromRoot(diagram_context)


def _geometries(plant, instances) -> GeometrySet:
    ids = [gid for inst in instances for b in plant.GetBodyIndices(inst)
           for gid in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    return GeometrySet(ids)


def build_ik_scene(X_WM: RigidTransform, obj: ObjectModel) -> IkScene:
    """Builds the IK plant (continuous, no controllers) with ``obj`` welded to the world at X_WM."""
    if not obj.convex_pieces_M:
        raise ValueError(f"object '{obj.spec.name}' has no convex collision pieces; rebuild it with build_object")
    builder = DiagramBuilder()
    plant, scene_graph = add_plant_and_scene_graph(builder)
    instances = robot_models.add_robot(plant)
    instance = plant.AddModelInstance(OBJECT_INSTANCE_NAME)
    body = plant.AddRigidBody("object", instance, SpatialInertia.SolidSphereWithMass(1.0, 0.05))
    plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WM)
    for i, piece in enumerate(obj.convex_pieces_M):
        piece = np.asarray(piece, dtype=float)
        if piece.ndim != 2 or piece.shape[1] != 3 or len(piece) < 4:
            raise ValueError(f"object '{obj.spec.name}' convex piece {i} must be (n >= 4, 3) vertices, "
                             f"got {piece.shape}")
        plant.RegisterCollisionGeometry(body, RigidTransform(), Convex(piece.T, f"piece{i}"), f"piece{i}",
                                        ProximityProperties())
    plant.Finalize()
    hand = _geometries(plant, [instances.allegro])
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(_geometries(plant, [instances.allegro, instances.mount])))
    diagram = builder.Build()
    grasp_context = diagram.CreateDefaultContext()
    pregrasp_context = diagram.CreateDefaultContext()
    sg_context = scene_graph.GetMyMutableContextFromRoot(grasp_context)
    scene_graph.collision_filter_manager(sg_context).Apply(
        CollisionFilterDeclaration().ExcludeBetween(hand, _geometries(plant, [instance])))
    return IkScene(diagram, plant, scene_graph, instances, instance, grasp_context, pregrasp_context)

