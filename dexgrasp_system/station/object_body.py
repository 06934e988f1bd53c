"""One library or mesh object as a rigid body of a plant: its mass, inertia and convex pieces (in M)."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Convex
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import RotationalInertia, SpatialInertia


def add_object_body(plant, name: str, model, props=None, rgba=None):
    """Adds ``model`` (an ObjectModel) as body ``name`` in a model instance of that name, M at its centre of
    mass; each convex piece is a collision geometry (``props``: ProximityProperties, else friction 1) and,
    given ``rgba``, a visual one. Returns the body. Call before Finalize()."""
    I = np.asarray(model.inertia_M)
    body = plant.AddRigidBody(name, plant.AddModelInstance(name), SpatialInertia.MakeFromCentralInertia(
        model.mass_kg, np.zeros(3), RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])))
    for i, piece in enumerate(model.convex_pieces_M):
        shape = Convex(np.asarray(piece, float).T, f"{name}_piece{i}")
        contact = props if props is not None else CoulombFriction(1.0, 1.0)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"piece{i}", contact)
        if rgba is not None:
            plant.RegisterVisualGeometry(body, RigidTransform(), shape, f"visual{i}", np.asarray(rgba, float))
    return body
