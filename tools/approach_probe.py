"""Probe: does the hand the station approaches with cut the object on its way in? Against the true mesh.

For a `run_station --out DIR` trial's `DIR/result.json`: the executed grasp (in M) and the approach hand the selector
chose (`pregrasp_q_allegro`), moved along the approach line from the grasp (f = 0) back to the pre-grasp (f = 1,
`pregrasp_retreat_m` along -x of H), against 6000 points of the object's true surface (the station's own check,
planning/preshape.py, sees only the camera's points). Prints the deepest mesh point inside the approach hand and
inside the grasp's own joints at each f, and which hand links hold the deepest points.

  python tools/approach_probe.py runs/…/result.json
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch
import trimesh

from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.hand.sdf import HandSdf
from dexgrasp_system.objects import build_object, find_object
from dexgrasp_system.planning.grasp_filter import retreated
from dexgrasp_system.planning.ik_config import load_ik_config


def main(paths: list[str]) -> None:
    kin = allegro_kinematics()
    sdf, retreat, shapes = HandSdf(kin), load_ik_config().pregrasp_retreat_m, kin.model.shapes
    for path in paths:
        r = json.loads(open(path).read())
        obj = build_object(find_object(r["object"]))
        pts_M = trimesh.sample.sample_surface_even(obj.mesh, 6000, seed=0)[0]
        g = np.asarray(r["chosen_grasp_M"])
        X_MH = grasp_poses(g[None])[0]
        hands = {"approach hand": np.asarray(r["pregrasp_q_allegro"]), "grasp joints": g[9:]}
        print(f"{path}: {r['object']} yaw {r['yaw_deg']}, {'held' if r['success'] else r['failure_reason']}")
        for f in np.linspace(0, 1, 6):
            p_H = (pts_M - retreated(X_MH, f * retreat)[:3, 3]) @ X_MH[:3, :3]
            cells = []
            for name, q in hands.items():
                per = sdf.per_shape(torch.as_tensor(q[None]), torch.as_tensor(p_H[None]))[0]  # (N, S)
                depth = -per.min(0).values  # per primitive, its deepest mesh point
                s = int(depth.argmax())
                cells.append(f"{name} {100 * max(float(depth[s]), 0.0):.2f} cm ({shapes[s].link})")
            print(f"  f {f:.1f} ({100 * f * retreat:.0f} cm back): " + "; ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:])
