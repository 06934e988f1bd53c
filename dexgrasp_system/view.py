"""``python -m dexgrasp_system.view --object NAME [--grasps FILE] [--record out.html]``

Shows an object of the library in Meshcat, with the partial clouds of its views (each placed by
its X_MO) and grasps (the hand at each pose; green held, red failed when ``--simulate`` runs the
grasp-trial simulator). Without ``--grasps`` it shows heuristic enclosing grasps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.view", description=__doc__.split("\n\n")[1])
    ap.add_argument("--object", required=True, help="an object name from `python -m dexgrasp_system.objects list`")
    ap.add_argument("--grasps", default=None, help="a grasp .npz file (frame M) written by grasp.save_grasps")
    ap.add_argument("--num-grasps", type=int, default=6, help="heuristic grasps to show when --grasps is not given")
    ap.add_argument("--views", type=int, default=3, help="how many partial views to render (default 3)")
    ap.add_argument("--simulate", default=None, choices=["strict", "dexdiffuser"],
                    help="run the grasp-trial simulator and colour grasps by outcome")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--record", default=None, metavar="FILE.html", help="write a standalone HTML replay")
    args = ap.parse_args(argv)
    if args.record is not None and not args.record.endswith(".html"):
        ap.error(f"--record takes a .html file name, got '{args.record}'")
    from dexgrasp_system.objects import find_object

    try:
        find_object(args.object)
    except ValueError as e:
        ap.error(f"--object: {e}")
    for name in ("num_grasps", "views"):
        if getattr(args, name) < 0:
            ap.error(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if not 0 <= args.seed < 2**32:
        ap.error(f"--seed must be an integer in [0, 2**32), got {args.seed}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    from dexgrasp_system import viz
    from dexgrasp_system.grasp import load_grasps
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.perception.views import render_views
    from dexgrasp_system.sim.sanity import heuristic_grasps

    obj = build_object(find_object(args.object))
    meshcat = viz.local_meshcat()
    viz.draw_mesh(meshcat, "object", obj.mesh.vertices, obj.mesh.faces)
    views = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=args.views, seed=args.seed) if args.views else []
    for k, view in enumerate(views):
        viz.draw_cloud(meshcat, f"views/view_{k}", view.p_OP, X_WF=view.X_MO)
    if args.grasps:
        grasps, frame, _ = load_grasps(args.grasps)
        if frame != "M":
            raise SystemExit(f"--grasps must hold grasps in the object frame M, '{args.grasps}' holds frame {frame}")
    else:
        grasps = heuristic_grasps(obj, args.num_grasps, np.random.default_rng(args.seed))
    colors = None
    summary = f"object {obj.spec.name} ({obj.spec.family}), {len(views)} views, {len(grasps)} grasps"
    if args.simulate:
        from dexgrasp_system.sim.trial import GraspTrialSimulator

        result = GraspTrialSimulator(obj, args.simulate).run(grasps)
        colors = [viz.GREEN if s else viz.RED for s in result.success]
        summary += f", {args.simulate}: {int(result.success.sum())}/{len(grasps)} held"
    viz.draw_hands(meshcat, "grasps", grasps, colors=colors)
    meshcat.SetProperty("/Axes", "visible", False)
    meshcat.SetCameraPose(camera_in_world=[0.22, -0.3, 0.18], target_in_world=[0.0, 0.0, 0.0])
    print(summary)
    if args.record:
        Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        Path(args.record).write_text(meshcat.StaticHtml())
        print(f"replay: {args.record}")
    elif sys.stdin.isatty():
        input(f"Meshcat at {meshcat.web_url()}; press Enter to exit. ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
