"""How the Panda looks: its published link meshes (the PyPI package ``rtb-data``) as visual geometry.

Our Panda URDF carries collision spheres, and the same spheres as its visuals so that it shows
without extra files. When ``rtb-data`` is installed (a dependency: ``make run`` installs it), the
stations dress the arm in Franka's own link meshes (``rtbdata/meshes/FRANKA-EMIKA/Panda/linkN.stl``,
in each link's frame, metres): the spheres lose their illustration and perception roles, and the
meshes take both, so Meshcat, the filmstrip camera and the simulated Kinect all see the real shape.
Collision geometry is untouched. The STL files are converted once to OBJ (Drake's mesh format) under
``${DEXGRASP_CACHE:-~/.cache/dexgrasp_system}/panda_meshes``.
"""

from __future__ import annotations

import os
from importlib.util import find_spec
from pathlib import Path

import numpy as np
from pydrake.geometry import Mesh, Role
from pydrake.math import RigidTransform

from dexgrasp_system.robot_models import PANDA_JOINT_NAMES

PANDA_MESH_LINKS = tuple(f"panda_link{i}" for i in range(len(PANDA_JOINT_NAMES) + 1))  # link0 .. link7
# Franka's white links and the darker grey of its joint covers, alternating as on the robot.
PANDA_RGBA = {k: (0.93, 0.93, 0.93, 1.0) if k % 2 == 0 else (0.82, 0.82, 0.85, 1.0) for k in range(8)}


def rtbdata_mesh_dir() -> Path | None:
    """``rtbdata/meshes/FRANKA-EMIKA/Panda`` of the installed rtb-data package, or None when it is absent."""
    spec = find_spec("rtbdata")
    if spec is None or not spec.submodule_search_locations:
        return None
    d = Path(next(iter(spec.submodule_search_locations))) / "meshes" / "FRANKA-EMIKA" / "Panda"
    return d if all((d / f"link{k}.stl").is_file() for k in range(len(PANDA_MESH_LINKS))) else None


def _cache_dir() -> Path:
    root = os.environ.get("DEXGRASP_CACHE") or Path.home() / ".cache" / "dexgrasp_system"
    return Path(root) / "panda_meshes"


def panda_mesh_files(source: Path | None = None) -> list[Path] | None:
    """OBJ files of panda_link0..7 (converted from rtb-data's STL once, then cached), or None without rtb-data."""
    import trimesh

    source = source if source is not None else rtbdata_mesh_dir()
    if source is None:
        return None
    out = []
    for k in range(len(PANDA_MESH_LINKS)):
        stl = source / f"link{k}.stl"
        stat = stl.stat()
        obj = _cache_dir() / f"link{k}_{stat.st_size}_{int(stat.st_mtime)}.obj"
        if not obj.is_file():
            obj.parent.mkdir(parents=True, exist_ok=True)
            mesh = trimesh.load(stl, force="mesh")
            tmp = obj.with_suffix(f".tmp{os.getpid()}")
            tmp.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True, include_texture=False))
            tmp.replace(obj)  # atomic: a concurrent station reads a whole file or none
        out.append(obj)
    return out


def dress_panda(plant, scene_graph, panda_instance, mesh_files: list[Path] | None = None) -> bool:
    """Gives the Panda its link meshes as visuals (see the module docstring). Call before Finalize().

    Returns False, changing nothing, when rtb-data is not installed (the arm keeps its sphere visuals).
    """
    files = mesh_files if mesh_files is not None else panda_mesh_files()
    if files is None:
        return False
    source = plant.get_source_id()
    for k, (link, obj) in enumerate(zip(PANDA_MESH_LINKS, files, strict=True)):
        body = plant.GetBodyByName(link, panda_instance)
        for gid in plant.GetVisualGeometriesForBody(body):
            for role in (Role.kIllustration, Role.kPerception):
                scene_graph.RemoveRole(source, gid, role)
        plant.RegisterVisualGeometry(body, RigidTransform(), Mesh(str(obj)), f"{link}_mesh",
                                     np.array(PANDA_RGBA[k]))
    return True
