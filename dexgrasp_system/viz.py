"""Drawing the project's things in Meshcat: object meshes, clouds and posed Allegro hands.

Hands are drawn from the URDF's visual primitives (rounded links, fingertips) posed by our torch
kinematics, so any number of grasps can be shown without a MultibodyPlant. Paths are Meshcat
scene-tree paths.
"""

from __future__ import annotations

import numpy as np
import torch
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud

from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.hand.kinematics import allegro_kinematics

GREEN = Rgba(0.15, 0.75, 0.3, 0.6)
RED = Rgba(0.85, 0.2, 0.15, 0.6)
GREY = Rgba(0.55, 0.55, 0.6, 0.6)
GHOST = Rgba(0.6, 0.6, 0.75, 0.25)  # candidate grasps: see-through, so the chosen one stands out
OBJECT = Rgba(0.9, 0.6, 0.2, 1.0)
CLOUD = Rgba(0.1, 0.55, 1.0, 1.0)


def local_meshcat() -> Meshcat:
    """A Meshcat server bound to localhost only."""
    return Meshcat(MeshcatParams(host="localhost"))


def aim_camera(meshcat: Meshcat, p_WC, p_WT) -> None:
    """Meshcat's camera at p_WC, orbiting the target p_WT (both in W, metres); e.g. a station's
    ``scenario.viewer.pose(...)``, which aims at the object's place so the replay opens on the action."""
    meshcat.SetCameraPose(camera_in_world=np.asarray(p_WC, float), target_in_world=np.asarray(p_WT, float))


def draw_mesh(meshcat: Meshcat, path: str, vertices: np.ndarray, faces: np.ndarray, X_WM=None,
              rgba: Rgba = OBJECT) -> None:
    meshcat.SetTriangleMesh(path, np.asarray(vertices, float).T, np.asarray(faces, np.int32).T, rgba)
    meshcat.SetTransform(path, RigidTransform(np.asarray(X_WM)) if X_WM is not None else RigidTransform())


def draw_cloud(meshcat: Meshcat, path: str, p_FP: np.ndarray, X_WF=None, rgba: Rgba = CLOUD,
               point_size: float = 0.003) -> None:
    """Points p_FP (N, 3) in frame F, with F posed at X_WF (4x4) in the viewer's world."""
    pts = np.asarray(p_FP, float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    cloud = PointCloud(len(pts))
    cloud.mutable_xyzs()[:] = pts.T
    meshcat.SetObject(path, cloud, point_size=point_size, rgba=rgba)
    meshcat.SetTransform(path, RigidTransform(np.asarray(X_WF)) if X_WF is not None else RigidTransform())


def _visual_shape(visual):
    """The Drake shape of a hand/urdf.UrdfVisual."""
    size = [float(v) for v in visual.size]
    return {"box": Box, "sphere": Sphere, "cylinder": Cylinder, "capsule": Capsule,
            "ellipsoid": Ellipsoid}[visual.kind](*size)


def draw_hands(meshcat: Meshcat, path: str, grasps_F, X_WF=None, colors=None) -> None:
    """One Allegro hand per grasp (B, 25) expressed in frame F, drawn as its URDF visuals.

    colors: one Rgba per grasp (the whole hand in it); default GHOST (see-through) for every grasp."""
    g = check_grasps(grasps_F).double()
    kin = allegro_kinematics()
    with torch.no_grad():
        X_HL = kin.forward(g[:, Q_SLICE]).numpy()
    X_FH = grasp_poses(g.numpy())
    X_WF = np.eye(4) if X_WF is None else np.asarray(X_WF)
    for b in range(g.shape[0]):
        rgba = colors[b] if colors is not None else GHOST
        for k, visual in enumerate(kin.model.visuals):
            X_WS = X_WF @ X_FH[b] @ X_HL[b, kin.link_index[visual.link]] @ visual.X_LS
            p = f"{path}/grasp_{b:03d}/{visual.link}_{k}"
            meshcat.SetObject(p, _visual_shape(visual), rgba)
            meshcat.SetTransform(p, RigidTransform(X_WS))

