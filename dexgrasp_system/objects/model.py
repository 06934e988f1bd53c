"""What the rest of the project needs from an object: its spec, and the model built from it.

An object is stored as an ObjectSpec (family + parameters + seed); ``build_object(spec)`` (in
``dexgrasp_system.objects.build``) regenerates its ObjectModel deterministically.
Frame M: the object's mesh frame. Its origin is the object's centre of mass; its axes are those
the family generator uses (for families that stand upright, +z is "up").
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class ObjectSpec:
    name: str  # unique within its set, e.g. "train_cylinder_0042"
    family: str  # a registered family, e.g. "box", "blob", "mug"
    params: dict = field(default_factory=dict)  # family parameters, SI units (metres)
    seed: int = 0  # for families with random structure (hulls, blobs)
    mass_kg: float | None = None  # published/real mass; None means density x volume
    density_kg_m3: float = 500.0  # used when mass_kg is None
    friction: float = 1.0  # Coulomb friction coefficient of the object's surface

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ObjectSpec:
        return cls(**json.loads(text))


@dataclass
class ObjectModel:
    spec: ObjectSpec
    mesh: object  # trimesh.Trimesh, watertight, vertices in M (metres)
    convex_pieces_M: list[np.ndarray]  # vertices (n_i, 3) of convex collision pieces, in M
    mass_kg: float
    inertia_M: np.ndarray  # (3, 3) rotational inertia about the centre of mass, axes of M, kg m^2

    @property
    def volume_m3(self) -> float:
        return float(self.mesh.volume)

    @property
    def extents_m(self) -> np.ndarray:
        return np.asarray(self.mesh.extents, dtype=float)
