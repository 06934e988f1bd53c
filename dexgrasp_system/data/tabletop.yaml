# Table-ready positives (python -m dexgrasp_system.data.tabletop): strict-held grasps of the object standing on
# a table at its base, palms from the top, for the families whose held grasps almost never clear a table.
# Why: of the plane family's 1386 strict positives on `train`, 3 clear the station's table filter
# (bench_results/table_clear_train.md), and the sampler mirrors it: 2-7 of 1000 of its grasps of toy_plane
# in the station clear the table (README, bench station), so the plane is never picked up.
version: 1
families: [plane]          # whose objects get a file
num: 256                   # grasps synthesised per object (about 10 min on one core for a plane)
seed: 0
min_normal_z: 0.7          # palms start where the outward normal points at least this far up: the top
table_at_closing: true     # the hand above the table at the strict closing target too (data.oracle_grasps)
