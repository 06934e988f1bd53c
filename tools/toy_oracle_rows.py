"""The two oracle rows on toy_plane alone, 5 yaws, trial seed 0, through bench.station's own one_trial:
``python tools/toy_oracle_rows.py OUT.json``. Used for the plane's supplement grown on its tipped table
(README "Data"); a whole `bench station --methods oracle,oracle-sustained` run takes 45 trials per row."""

import json
import sys

from dexgrasp_system.bench.station import replay_in_grasp_trial, trial_batch

KEEP = ("method", "object", "yaw_deg", "success", "failure_reason", "chosen_index", "table_rejected", "grasps_tried",
        "ik_attempts", "moved_approach_cm", "moved_close_cm", "max_rise_cm", "strict_held")

if __name__ == "__main__":
    rows = []
    for m in ("oracle", "oracle-sustained"):
        rows += trial_batch(m, "toy_plane", [0.0, 72.0, 144.0, 216.0, 288.0], None, seed=0)
    replay_in_grasp_trial(rows)
    for r in rows:
        print({k: r.get(k) for k in KEEP}, flush=True)
    with open(sys.argv[1], "w") as f:
        json.dump([{k: r.get(k) for k in KEEP} for r in rows], f, indent=1, default=str)
