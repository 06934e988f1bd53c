# CR: refinement of planned grasps against the observed cloud and the support plane
# (planning/cloud_refine.py). Metres and radians. Version-bump when an energy or the optimiser changes.
version: 2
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
