"""``bench planner``: planning time per method for 200 grasps, stage by stage (the paper's timing table).

Compute time does not depend on the weights, so the models are freshly initialised with the default
(compact) configs, plus the compact DexSampler with FiLM (``compact-film``, the architecture that ships,
recipe.yaml) for FILM_METHODS and the paper-size DexSampler for ``dexs-bps`` and ``dexs-bps-ddim``. The
cloud is a real partial view of `mustard_bottle` (for the unidexgrasp methods, the complete cloud of that
view's frame, perception/complete.py). Every method runs ``repeats`` times after one warm-up, side
by side in one process on one torch thread; rows give medians.
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.bench.common import write_report
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.registry import KINDS, RunSize
from dexgrasp_system.objects import build_object, find_object
from dexgrasp_system.perception.complete import complete_cloud_O
from dexgrasp_system.perception.views import render_views
from dexgrasp_system.planning import METHODS, GraspPlanner
from dexgrasp_system.planning.methods import FEW_STEPS
from dexgrasp_system.planning.planner import UNIDEX_METHODS, PlannerConfig, parse_method

STAGES = ("encode", "sample", "refine", "evaluate")
# timed again on the FiLM sampler: DDPM and the few-step default, each without and with ESR-2
FILM_METHODS = ("dexs-bps", "dexs-bps-esr2", "dexs-bps-dpm", "dexs-bps-esr2-dpm")


def _planner(paper_size: bool, film: bool = False, config: PlannerConfig | None = None) -> GraspPlanner:
    """Every registered model kind (models/registry.py), freshly initialised at its default config."""
    torch.manual_seed(0)
    size = RunSize(paper_size=paper_size, film=film)
    return GraspPlanner(**{k.planner_arg: k.build(size) for k in KINDS.values()}, bps=BpsBasis.make(size.num_bps),
                        normalizer=GraspNormalizer.from_kinematics(allegro_kinematics()), config=config)


def esr_chains(method: str, config: PlannerConfig, num_grasps: int) -> int:
    """How many of the grasps the method's ESR refines (0: no ESR)."""
    if parse_method(method).refinement == "none":
        return 0
    return num_grasps if config.esr_top_k is None else min(config.esr_top_k, num_grasps)


def run(quick: bool = False, json_path=None, mesh_dir=None) -> dict:
    torch.set_num_threads(1)
    repeats = 2 if quick else 5
    num_grasps = 200
    obj = build_object(find_object("mustard_bottle"))
    view = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=1, seed=0)[0]
    clouds = {False: view.p_OP, True: complete_cloud_O(obj.mesh, view.X_MO)}
    runs = [("compact", m) for m in (METHODS if not quick else ("ffhnet", "dexs-bps-ddim", "dexs-bps-esr2"))]
    runs += [("compact-film", m) for m in (FILM_METHODS if not quick else FILM_METHODS[1::2])]
    runs += [("compact-film-esr-all", m) for m in FILM_METHODS if parse_method(m).refinement != "none"]
    runs += [("paper", m) for m in (("dexs-bps", "dexs-bps-ddim") if not quick else ("dexs-bps-ddim",))]
    planners = {"compact": _planner(False), "compact-film": _planner(False, film=True), "paper": _planner(True),
                "compact-film-esr-all": _planner(False, film=True, config=PlannerConfig(esr_top_k=None))}
    rows = []
    for size, method in tqdm(runs, desc="bench planner", unit="method"):
        planner = planners[size]
        cloud = clouds[method in UNIDEX_METHODS]
        planner.plan(cloud, num_grasps=num_grasps, method=method, seed=0)  # warm-up
        times = [planner.plan(cloud, num_grasps=num_grasps, method=method, seed=k).timings_ms
                 for k in range(repeats)]
        row = {"method": method, "num_grasps": num_grasps, "sampler_size": size,
               "median_ms": float(np.median([t["total"] for t in times]))}
        for stage in STAGES:
            row[f"{stage}_ms"] = float(np.median([t[stage] for t in times]))
        row["esr_chains"] = esr_chains(method, planner.config, num_grasps)
        row["repeats"] = repeats
        rows.append(row)
    notes = ("Fresh weights (compute time does not depend on them); one torch thread; medians of "
             f"{repeats} runs after a warm-up. `compact` = the default DexSampler (256 wide, 2 blocks), "
             "`compact-film` = the same with FiLM (the shipped DexS-BPS), `paper` = 512 wide, 4 blocks, 8 heads "
             f"of 64, `compact-film-esr-all` = `compact-film` with ESR on all the grasps (esr_top_k None, as the "
             f"paper) instead of the {PlannerConfig().esr_top_k} best-scored. DDPM uses 100 steps, the few-step "
             f"solvers (-ddim, -dpm, ...) {FEW_STEPS}; ESR {PlannerConfig().esr_steps} steps per phase; "
             "esr_chains: how many grasps ESR refines.")
    return write_report("planner", rows, json_path, notes)
