"""Probe: autoguidance (Karras et al. 2024, "Guiding a diffusion model with a bad version of itself") on DexSampler.

Each denoising step's output of the shipped sampler, D_good, is pushed away from a weaker sampler's, D_bad, on the
same BPS: D = D_bad + w (D_good - D_bad); w = 1 is the shipped sampler, bit for bit. The weak one is any DexSampler
checkpoint on the same BPS basis, e.g. the recipe cut to 3000 steps:
`python -m dexgrasp_system.train --model sampler --steps 3000 --out DIR --runs DIR/runs`. Evaluated as
guidance_probe.py does (bench.grasps.evaluate_object: bench grasps' views, both protocols), one JSON line per
(object, method) to --out, and its table at the end. Not in the package: it wraps the planner's loaded sampler.

  cd tools && python autoguidance_probe.py --bad DIR/dexs_bps --ws 1.5,2 --names sampler-held-out --out ag.jsonl
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from guidance_probe import EVALUATOR_HELD_OUT, SAMPLER_HELD_OUT, spread, table

import dexgrasp_system.bench.grasps as bench_grasps
from dexgrasp_system.models.checkpoint import load_checkpoint
from dexgrasp_system.objects import build_object, find_object
from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR


@dataclass(frozen=True)
class PairCache:
    """Both samplers' condition caches; sample() reads num_clouds and context.device."""

    good: object
    bad: object

    @property
    def num_clouds(self) -> int:
        return self.good.num_clouds

    @property
    def context(self) -> torch.Tensor:
        return self.good.context


class AutoGuided(torch.nn.Module):
    """A DexSampler stand-in for models.diffusion.sample: encode_condition and denoise of the guided pair."""

    def __init__(self, good, bad, w: float):
        super().__init__()
        self.good, self.bad, self.w = good, bad, float(w)
        self.config = good.config

    def encode_condition(self, condition):
        return PairCache(self.good.encode_condition(condition), self.bad.encode_condition(condition))

    def denoise(self, x_t, t, cache: PairCache, cloud_index):
        d_bad = self.bad.denoise(x_t, t, cache.bad, cloud_index)
        return d_bad + self.w * (self.good.denoise(x_t, t, cache.good, cloud_index) - d_bad)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bad", required=True, help="the weak DexSampler checkpoint (path without extension)")
    ap.add_argument("--ws", default="1.5,2", help="comma-separated guidance weights w (1: unguided)")
    ap.add_argument("--method", default="dexs-bps-ddpms", help="a plain DexS-BPS method name")
    ap.add_argument("--names", default="sampler-held-out")
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS_DIR))
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    names = {"evaluator-held-out": EVALUATOR_HELD_OUT, "sampler-held-out": SAMPLER_HELD_OUT}.get(a.names, a.names)
    torch.set_num_threads(1)
    bad = load_checkpoint(a.bad)
    good = load_checkpoint(Path(a.weights) / "dexs_bps")
    if not torch.equal(bad.bps.b_OB, good.bps.b_OB):
        raise SystemExit(f"{a.bad} was trained on another BPS basis than {a.weights}/dexs_bps")
    w_now = {"w": 1.0}
    unguided_planner_for = bench_grasps.planner_for

    def guided_planner_for(planners, weights_dir, overrides):
        key = ("autoguidance", w_now["w"], tuple(sorted(overrides.items())))
        if key not in planners:
            p = unguided_planner_for({}, weights_dir, overrides)
            if w_now["w"] != 1.0:
                p.models["sampler"] = AutoGuided(p.models["sampler"], bad.model, w_now["w"])
            planners[key] = p
        return planners[key]

    bench_grasps.planner_for = guided_planner_for
    out = Path(a.out)
    lines = out.read_text().splitlines() if out.is_file() else []
    done = {(d["object"], d["method"]) for d in map(json.loads, lines)}
    for name in [n for n in names.split(",") if n]:
        for w in map(float, a.ws.split(",")):
            label = a.method if w == 1.0 else f"{a.method}+autoguidance@w={w:g}"
            if (name, label) in done:
                continue
            w_now["w"] = w
            r = bench_grasps.evaluate_object(build_object(find_object(name)), (a.method,), 2, 20, a.weights)[a.method]
            if "error" in r:
                raise SystemExit(f"{name} {label}: {r['error']}")
            s = r["success"]
            with out.open("a") as f:
                f.write(json.dumps({"object": name, "method": label, "n": int(len(s["strict"])),
                                    "strict": int(s["strict"].sum()), "dexdiffuser": int(s["dexdiffuser"].sum()),
                                    "pen_cm_mean": float(100 * np.mean(r["penetration_m"])),
                                    "plan_ms": [float(v) for v in r["plan_ms"]],
                                    **dict(zip(("spread_cm", "spread_deg"), spread(r["grasps_M"], 20),
                                               strict=True))}) + "\n")
    print(table([json.loads(x) for x in out.read_text().splitlines()]))


if __name__ == "__main__":
    main()
