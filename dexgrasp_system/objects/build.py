"""``build_object(spec) -> ObjectModel``: mesh, convex pieces, mass and inertia from an ObjectSpec.

Procedural objects are rebuilt deterministically from (family, params, seed) and kept in a small
in-memory cache keyed by the spec's JSON; callers get their own copy of the mesh and arrays.
User meshes (family "mesh", params {"path", "scale"}) are reloaded from their file every time.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import trimesh

from dexgrasp_system.objects.collision import convex_pieces
from dexgrasp_system.objects.families import make_mesh
from dexgrasp_system.objects.mesh_import import load_mesh_file
from dexgrasp_system.objects.meshing import centre_on_com
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec

MESH_FAMILY = "mesh"  # a user mesh file: params {"path": str, "scale": float}


def check_spec(spec: ObjectSpec) -> None:
    """Raises ValueError naming the first bad physical field of a spec."""
    if not isinstance(spec, ObjectSpec):
        raise ValueError(f"expected an ObjectSpec, got {type(spec).__name__}")
    if spec.mass_kg is not None and not (np.isfinite(spec.mass_kg) and spec.mass_kg > 0):
        raise ValueError(f"object '{spec.name}': {spec.mass_kg=} must be > 0 kg, or None to use density x volume")
    if not (np.isfinite(spec.density_kg_m3) and spec.density_kg_m3 > 0):
        raise ValueError(f"object '{spec.name}': {spec.density_kg_m3=} must be > 0 kg/m^3")
    if not (np.isfinite(spec.friction) and spec.friction >= 0):
        raise ValueError(f"object '{spec.name}': {spec.friction=} must be >= 0")


def mass_and_inertia(mesh: trimesh.Trimesh, spec: ObjectSpec) -> tuple[float, np.ndarray]:
    """(mass kg, inertia (3, 3) about the centre of mass in axes of M, kg m^2) of a uniform solid.

    Mass is spec.mass_kg if given, else density x volume; the inertia is the mesh's, scaled to that mass.
    """
    props = trimesh.triangles.mass_properties(mesh.triangles, density=1.0)  # inertia about the COM
    mass = float(spec.mass_kg) if spec.mass_kg is not None else spec.density_kg_m3 * float(props.volume)
    inertia = np.asarray(props.inertia, dtype=float) * (mass / float(props.mass))
    return mass, (inertia + inertia.T) / 2


def _model(spec: ObjectSpec, mesh: trimesh.Trimesh, pieces: list[np.ndarray] | None) -> ObjectModel:
    mass, inertia = mass_and_inertia(mesh, spec)
    return ObjectModel(spec=spec, mesh=mesh, convex_pieces_M=convex_pieces(mesh, pieces), mass_kg=mass,
                       inertia_M=inertia)


@lru_cache(maxsize=128)
def _build_procedural(spec_json: str) -> ObjectModel:
    spec = ObjectSpec.from_json(spec_json)
    mesh, pieces = make_mesh(spec.family, spec.params, spec.seed)
    return _model(spec, mesh, pieces)


def _build_user_mesh(spec: ObjectSpec) -> ObjectModel:
    if "path" not in spec.params:
        raise ValueError(f"object '{spec.name}': family 'mesh' needs params {{'path': FILE, 'scale': 1.0}}")
    mesh = load_mesh_file(spec.params["path"], scale=float(spec.params.get("scale", 1.0)))
    mesh, _ = centre_on_com(mesh, None)
    return _model(spec, mesh, None)


def _copy(model: ObjectModel, spec: ObjectSpec) -> ObjectModel:
    return ObjectModel(spec=spec, mesh=model.mesh.copy(), convex_pieces_M=[p.copy() for p in model.convex_pieces_M],
                       mass_kg=model.mass_kg, inertia_M=model.inertia_M.copy())


def build_object(spec: ObjectSpec) -> ObjectModel:
    """The ObjectModel of a spec: watertight mesh and convex pieces in M (origin at the centre of mass),
    mass and inertia. Unknown families raise ValueError listing the known ones."""
    check_spec(spec)
    if spec.family == MESH_FAMILY:
        return _build_user_mesh(spec)
    return _copy(_build_procedural(spec.to_json()), spec)
