"""Probe: how wide is the basin of a grasp that holds, and where do the sampler's grasps fall out of it?

The sampler's clean-grasp estimate is about a centimetre off at the lowest noise levels (lowt_probe.py), and
`strict` fails a grasp that starts more than 5 mm inside the object. This measures, on bench fidelity's 8 `train`
objects and the dataset's own first 2 views, under `strict` on the true mesh:
  - the object's positives (up to --positives a object, synthesised and held jitters), and the sampler's grasps
    (`--method`, --grasps a view), each as they are;
  - each moved back along its approach (-x of the hand frame H, whose +x points into the object) by d mm;
  - each moved by an isotropic translation of s mm (one draw, fixed seed);
  - (--open) each with its flexion joints opened by r mrad, which also opens the trial's closing target.
Per (kind, move): strict success, median start penetration, and the failures by kind. A positive that stops
holding under a few millimetres of noise is one a sampler with a centimetre of error cannot reproduce; a sample
that holds once moved back fails by starting inside, not by where it is.

  python tools/fidelity_probes/margin_probe.py --out bench_results/fidelity_probes/margin.jsonl
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np


def moves(retreats_mm: list[float], noise_mm: list[float], open_mrad: list[float]) -> list[tuple[str, float]]:
    return ([("as is", 0.0)] + [("back", d) for d in retreats_mm] + [("noise", s) for s in noise_mm]
            + [("open", r) for r in open_mrad])


def moved(g: np.ndarray, kind: str, mm: float, rng: np.random.Generator, squeeze_mask=None) -> np.ndarray:
    """Metric grasps g (B, 25) in M with the hand root moved: back along -x of H by mm, or by N(0, (mm)^2 I);
    or ("open") the joints ``squeeze_mask`` (16,) opened by mm milliradians (not clipped here; the trial clips
    its own closing targets to the joint limits)."""
    import torch

    from dexgrasp_system.grasp.rotations import rot6d_to_matrix

    out = g.copy()
    if kind == "back":
        R = rot6d_to_matrix(torch.as_tensor(g[:, 3:9]), check=False).numpy()
        out[:, :3] -= 1e-3 * mm * R[:, :, 0]
    elif kind == "noise":
        out[:, :3] += 1e-3 * mm * rng.standard_normal((len(g), 3))
    elif kind == "open":
        from dexgrasp_system.grasp.representation import Q_SLICE

        out[:, Q_SLICE] -= 1e-3 * mm * np.asarray(squeeze_mask, float)
    return out


def table(lines: list[dict]) -> str:
    out = ["| grasps | move | n | strict % | median start pen. cm | failures |", "|---|---|---|---|---|---|"]
    keys = sorted({(d["kind"], d["move"], d["mm"]) for d in lines}, key=lambda k: (k[0] != "positives", k[1], k[2]))
    for kind, move, mm in keys:
        ls = [d for d in lines if (d["kind"], d["move"], d["mm"]) == (kind, move, mm)]
        held = np.concatenate([d["held"] for d in ls])
        pen = np.concatenate([d["pen_cm"] for d in ls])
        fails = collections.Counter(f for d in ls for f in d["failure"] if f)
        what = ", ".join(f"{k} {v}" for k, v in fails.most_common())
        label = move if move == "as is" else f"{move} {mm:g} {'mrad' if move == 'open' else 'mm'}"
        out.append(f"| {kind} | {label} | {len(held)} | {100 * held.mean():.1f} | {np.median(pen):.2f} | {what} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="dexs-bps-ddpms")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20, help="sampled grasps a view")
    ap.add_argument("--positives", type=int, default=40, help="positives an object (a fixed random subset)")
    ap.add_argument("--back", default="3,6,10", help="mm moved back along the approach")
    ap.add_argument("--noise", default="3,6,10", help="mm of isotropic translation noise (sd a axis)")
    ap.add_argument("--open", default="", help="mrad the squeeze joints are opened by (flexion joints)")
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, one per (object, kind, move); resumes")
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args()
    done = [json.loads(x) for x in a.out.read_text().splitlines()] if a.out.exists() else []
    done = list({(d["object"], d["kind"], d["move"], d["mm"]): d for d in reversed(done)}.values())[::-1]  # once
    if a.table_only:
        print(table(done))
        return
    import torch

    from dexgrasp_system.bench.fidelity import DEFAULT_OBJECTS, SOURCES
    from dexgrasp_system.data.loader import GraspDataset
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    torch.set_num_threads(1)
    todo = moves(*([float(x) for x in arg.split(",") if x] for arg in (a.back, a.noise, a.open)))
    have = {(d["object"], d["kind"], d["move"], d["mm"]) for d in done}
    ds = GraspDataset(None, ("train",), "strict", sources=SOURCES)
    planner = GraspPlanner.from_pretrained(a.weights or DEFAULT_WEIGHTS_DIR)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for name in DEFAULT_OBJECTS:
        if all((name, k, m, mm) in have for k in ("positives", "samples") for m, mm in todo):
            continue
        o = ds.object_grasps(name)
        pos = o.grasps_M[o.labels].astype(np.float64)
        pick = np.random.default_rng(0).permutation(len(pos))[: a.positives]
        samples = np.concatenate([transform_grasps(ds.cloud(name, v)[1], planner.plan(
            ds.cloud(name, v)[0], a.grasps, a.method, seed=v).grasps_O) for v in range(a.views)])
        sim = GraspTrialSimulator(build_object(o.spec), "strict")
        for kind, g in (("positives", pos[np.sort(pick)]), ("samples", samples)):
            for i, (move, mm) in enumerate(todo):
                if (name, kind, move, mm) in have:
                    continue
                r = sim.run(moved(g, move, mm, np.random.default_rng(100 + i), sim.protocol.squeeze_mask))
                line = {"object": name, "kind": kind, "move": move, "mm": mm,
                        "held": np.asarray(r.success, bool).tolist(), "failure": list(r.failure),
                        "pen_cm": np.round(100 * np.asarray(r.initial_penetration_m), 3).tolist()}
                with a.out.open("a") as f:
                    f.write(json.dumps(line) + "\n")
                done.append(line)
                print(f"{name} {kind} {move} {mm:g}: {np.mean(line['held']):.2f}", flush=True)
    print(table(done))


if __name__ == "__main__":
    main()
