"""Reference grasps with known outcomes, for tests and benchmarks.

``close_until_contact`` is a simple heuristic: with the palm posed near the object, each finger's
flexion joints close together, in small steps, until that finger touches the surface. It makes
enclosing grasps without any learning, so the simulator can be checked against cases whose
answers are known (an enclosing grasp holds; a hand 10 cm away does not; ...).
"""

from __future__ import annotations

import numpy as np

from dexgrasp_system.grasp.representation import make_grasps
from dexgrasp_system.hand import joint_roles
from dexgrasp_system.sim.penetration import PenetrationQuery

# The joints that close each finger (its flexion joints; for the thumb also its opposition, which swings
# it towards the palm), and the links its surface points live on: from the one joint-role table.
FINGERS = {f: (joint_roles.joints(("flexion", "opposition"), f), joint_roles.FINGER_LINKS[f])
           for f in joint_roles.FINGERS}


def close_until_contact(query: PenetrationQuery, X_MH: np.ndarray, q_open: np.ndarray, fingers=tuple(FINGERS),
                        step: float = 0.02, contact_m: float = 0.002, max_steps: int = 120) -> np.ndarray:
    """Closes the named fingers of a hand at X_MH (4x4) from q_open (16,) until each touches the object.

    Returns the grasp (25,) in M. Fingers not named stay at q_open.
    """
    q = np.array(q_open, dtype=float)
    lo, hi = (t.numpy() for t in query._kin.limits(dtype=__import__("torch").float64))
    link_of = query._points.link_idx.numpy()
    link_names = np.array([query._kin.links[i] for i in link_of])
    # A finger's points move only with its own joints, so all fingers close together, each stopping
    # at its own first contact: the same result as closing them one after another, in a quarter of the
    # FK and distance evaluations.
    active = {f: (list(FINGERS[f][0]), np.isin(link_names, FINGERS[f][1])) for f in fingers}
    for _ in range(max_steps):
        if not active:
            break
        g = make_grasps(X_MH[None, :3, 3], X_MH[None, :3, :3], q[None])
        p_MP, outer = query.hand_points_M(g)
        for finger, (joints, mask) in list(active.items()):
            sd = query.signed_distance_M(p_MP[0][mask & outer[0]])
            nxt = np.clip(q[joints] + step, lo[joints], hi[joints])
            if sd.min() < contact_m or np.allclose(nxt, q[joints]):
                del active[finger]
            else:
                q[joints] = nxt
    return make_grasps(X_MH[None, :3, 3], X_MH[None, :3, :3], q[None])[0]


def palm_facing_pose(p_MC: np.ndarray, approach_M: np.ndarray, up_M: np.ndarray, standoff_m: float) -> np.ndarray:
    """X_MH with the palm (+x of H) facing along ``approach_M`` towards the point p_MC.

    The palm's front face is placed ``standoff_m`` before p_MC along the approach; the fingers
    (+z of H) point along ``up_M`` (made orthogonal to the approach). The palm's centre sits
    0.05 m along +z of H, so that is where the point is aimed.
    """
    x = np.asarray(approach_M, float) / np.linalg.norm(approach_M)
    z = np.asarray(up_M, float) - np.dot(up_M, x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    palm_front_H = np.array([0.0111, 0.0, 0.05])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = np.asarray(p_MC, float) - x * standoff_m - R @ palm_front_H
    return X


def heuristic_grasps(obj, num_grasps: int, rng: np.random.Generator, standoff_m: float = 0.015,
                     query: PenetrationQuery | None = None) -> np.ndarray:
    """Enclosing grasps (N, 25) in M from random palm approaches, closed with ``close_until_contact``.

    Each approach points from a random direction at the object's centre; the palm stops where its
    ray first meets the surface, ``standoff_m`` before it. A baseline and a benchmark workload,
    not a grasp synthesiser.
    """
    query = query or PenetrationQuery(obj.mesh)
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(obj.mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(obj.mesh.faces, np.uint32)))
    q_open = np.zeros(16)
    q_open[12] = 0.3
    out = []
    while len(out) < num_grasps:
        approach = rng.normal(size=3)
        approach /= np.linalg.norm(approach)
        up = np.cross(approach, rng.normal(size=3))
        if np.linalg.norm(up) < 1e-6:
            continue
        start = -0.5 * approach
        ray = o3d.core.Tensor(np.concatenate([start, approach])[None].astype(np.float32))
        t = float(scene.cast_rays(ray)["t_hit"].numpy()[0])
        if not np.isfinite(t):
            continue
        X_MH = palm_facing_pose(start + t * approach, approach, up, standoff_m)
        out.append(close_until_contact(query, X_MH, q_open))
    return np.stack(out)
