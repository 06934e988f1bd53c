# CR: refinement of planned grasps against the observed cloud and the support plane
# (planning/cloud_refine.py). Metres and radians. Version-bump when an energy or the optimiser changes.
version: 3
# steps 60, w_contact 10 and cloud_points 1024 (were 30, 5 and 512): chosen with the ShapeCompleter's hidden
# surface on 10 of its held-out train objects (tools/completion_probe.py, bench_results/completion_probe.md),
# never on test objects.
steps: 60                 # Adam steps, warm-started from the sample; the step sizes decay (cosine) to 0
lr_translation_m: 0.002   # Adam step size of the hand position (m): at most steps x this of motion
lr_rot6d: 0.02            # ... of the rotation's 6D representation (unitless; re-orthonormalised after)
lr_joints_rad: 0.02       # ... of the 16 joints
cloud_points: 1024        # observed points tested against the hand SDF (a fixed subsample of the cloud; 512 let a
                          # fingertip sink 6-7 mm between the points of a box face, tests/test_planning_cloud_refine.py)
hand_points: 256          # hand-surface points tested against the support plane
w_pen: 10.0               # summed depth (m) of observed points inside the hand
# version 3: adds the inside term (hand-surface points behind the cloud's outward normals), which pen cannot see
# when a hand sinks deep into a large object. It is OFF (w_inside 0): on 14 held-out train objects
# (tools/cr_rank_probe.py --sets train --skip 450 --objects 16 --cr w_inside=10) it halved the mean start
# penetration (5.4 -> 2.2 mm) but lost strict success (61.3 -> 57.9 %; goblet 80 -> 62 %, plane 72 -> 55 %):
# hands pushed out of the object held less often. README, "Refinement against the camera's cloud".
w_inside: 0.0             # summed depth (m) of hand-surface points inside the object, by their nearest cloud point's normal
inside_tolerance_m: 0.003 # depth not counted: normal estimates and a sampled surface are only this good
inside_neighbours: 8      # a hand point is inside only when it is behind all of its this many nearest points' planes
inside_max_m: 0.08        # hand points farther than this from every cloud point are not judged
normal_neighbours: 16     # points in each normal's PCA
normal_grazing: 0.2       # observed normals face the camera (+z of O is its view), except those with |n_z| below
                          # this (seen edge-on); those and the predicted ones are turned away from the centroid
w_contact: 10.0           # per finger, the distance (m) beyond contact_tolerance_m from its nearest candidate to the cloud
contact_tolerance_m: 0.004
w_table: 10.0             # summed depth (m) of hand points closer to the support plane than table_clearance_m
table_clearance_m: 0.005
# the pre-grasp's retreat is the station's, controllers/ik.yaml pregrasp_retreat_m
w_spen: 1.0               # finger-finger keypoints closer than spen_threshold_m (as grasp synthesis)
spen_threshold_m: 0.02 
w_joints: 10.0            # joint-limit violation (rad)
w_prox: 1.0               # (|t - t0| / prox_scale_m)^2: the sample's place is evidence too
prox_scale_m: 0.03
