"""Import a user's mesh file (OBJ, STL, PLY) as an ObjectModel, with checks a user can act on.

The file must hold one watertight body of sensible size for an Allegro hand after scaling (largest
extent 1 cm to 50 cm). The imported object gets frame M at its centre of mass (axes as in the file)
and CoACD convex pieces (cached, see ``objects.collision``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import trimesh

from dexgrasp_system.objects.model import ObjectModel, ObjectSpec

log = logging.getLogger(__name__)

SUPPORTED_SUFFIXES = (".obj", ".stl", ".ply")
MIN_EXTENT_M = 0.01  # smaller than this cannot be grasped (or the file is in metres while meant as cm)
MAX_EXTENT_M = 0.5  # larger than this does not fit an Allegro hand
MILLIMETRE_EXTENT_M = 2.0  # larger than this is almost surely a file in millimetres
MIN_VOLUME_M3 = 1e-9  # 1 mm^3


def _nonfinite_vertices_in_obj(path: Path) -> list[int]:
    """1-based indices of OBJ vertices whose coordinates are NaN or infinite (trimesh drops them silently)."""
    bad, k = [], 0
    with open(path, errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                k += 1
                try:
                    if not all(np.isfinite(float(v)) for v in line.split()[1:4]):
                        bad.append(k)
                except ValueError:
                    bad.append(k)
    return bad


def _read(path: Path) -> trimesh.Trimesh:
    if path.suffix.lower() == ".obj" and (bad := _nonfinite_vertices_in_obj(path)):
        raise ValueError(f"'{path}' has {len(bad)} vertices with NaN, infinite or unreadable coordinates (first: "
                         f"vertex {bad[0]}). Repair or re-export the mesh.")
    try:
        # unprocessed first: processing drops NaN vertices, which must be reported as such
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds on bad input; all mean "unreadable"
        raise ValueError(f"could not read '{path}' as a {path.suffix[1:].upper()} mesh ({type(e).__name__}: {e}). "
                         "Is the file complete? Re-export it from your CAD or mesh tool.") from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"'{path}' contains no triangles. Is the file complete? Re-export it as a triangle mesh.")
    bad = ~np.isfinite(np.asarray(loaded.vertices)).all(axis=1)
    if bad.any():
        raise ValueError(f"'{path}' has {int(bad.sum())} vertices with NaN or infinite coordinates (first: vertex "
                         f"{int(np.flatnonzero(bad)[0]) + 1}). Repair or re-export the mesh.")
    return trimesh.Trimesh(vertices=loaded.vertices, faces=loaded.faces, process=True)


def _check_size(path: Path, extent: float, scale: float) -> None:
    if extent > MILLIMETRE_EXTENT_M:
        raise ValueError(f"'{path}' is {extent:.3g} m across at scale={scale}: it is probably in millimetres. "
                         f"Pass scale={0.001 * scale:g} (scale=0.001 for a file in mm; on the command line "
                         f"--mesh-scale {0.001 * scale:g}).")
    if extent > MAX_EXTENT_M:
        raise ValueError(f"'{path}' is {extent:.3g} m across at scale={scale}: too large for an Allegro hand "
                         f"(at most {MAX_EXTENT_M} m). Check the units, or pass a smaller scale.")
    if extent < MIN_EXTENT_M:
        raise ValueError(f"'{path}' is only {extent * 1000:.3g} mm across at scale={scale}: too small to grasp "
                         f"(at least {MIN_EXTENT_M * 100:g} cm). Check the units, or pass a larger scale.")


def load_mesh_file(path: str | Path, scale: float = 1.0) -> trimesh.Trimesh:
    """The mesh in ``path`` scaled by ``scale`` (to metres), checked to be one watertight, outward-wound,
    sensibly sized solid. Frame: the file's, scaled (not yet moved to the centre of mass).

    Raises FileNotFoundError if there is no such file and ValueError for anything else wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: '{path}'")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise ValueError(f"'{path}': unsupported mesh format '{path.suffix}'; use one of {SUPPORTED_SUFFIXES}")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"{scale=} must be a finite number > 0 (the factor that converts the file's units to metres)")
    mesh = _read(path)  # its vertices are finite: _read names the ones that are not
    mesh.apply_scale(scale)
    _check_size(path, float(np.max(mesh.extents)), scale)
    if (bodies := mesh.body_count) > 1:
        raise ValueError(f"'{path}' holds {bodies} separate bodies; import one object per file "
                         "(split it, e.g. with trimesh's mesh.split(), or join the parts in a mesh tool).")
    if not mesh.is_watertight:
        raise ValueError(f"'{path}' is not watertight (it has holes or open edges), so it has no volume or mass. "
                         "Repair it, e.g. trimesh.repair.fill_holes(mesh), or MeshLab 'Close Holes' / "
                         "Blender's 3D-Print Toolbox, and export again.")
    if not mesh.is_winding_consistent:
        raise ValueError(f"'{path}' has inconsistent face winding. Repair it, e.g. trimesh.repair.fix_winding(mesh).")
    if mesh.volume < 0:
        log.info("'%s' is wound inside-out; flipping its faces", path)
        mesh.invert()
    if not mesh.volume > MIN_VOLUME_M3:
        raise ValueError(f"'{path}' is degenerate: volume {mesh.volume:.3g} m^3 (flat or collapsed). "
                         "Check the file and the scale.")
    return mesh


def import_mesh(path: str | Path, name: str | None = None, scale: float = 1.0, mass_kg: float | None = None,
                density: float = 500.0) -> ObjectModel:
    """An ObjectModel of a user mesh file: frame M at its centre of mass, CoACD convex pieces.

    scale converts the file's units to metres (0.001 for millimetres). mass_kg, if given, overrides
    density (kg/m^3) x volume. The spec (family "mesh") records the absolute path and scale.
    """
    from dexgrasp_system.objects.build import MESH_FAMILY, build_object

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: '{path}'")
    spec = ObjectSpec(name=name or path.stem, family=MESH_FAMILY,
                      params={"path": str(path.resolve()), "scale": float(scale)},
                      mass_kg=None if mass_kg is None else float(mass_kg), density_kg_m3=float(density))
    return build_object(spec)
