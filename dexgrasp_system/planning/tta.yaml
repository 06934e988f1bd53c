# UniDexGrasp's test-time adaptation (planning/tta.py; method suffix -tta). Metres and radians.
# Version-bump when an energy or the optimiser changes.
version: 1
steps: 50                  # Adam steps from the sampled grasp; the step sizes decay (cosine) to 0
lr_translation_m: 0.002    # Adam step size of the hand position (m): at most steps x this of motion
lr_rot6d: 0.02             # ... of the rotation's 6D representation (re-orthonormalised after)
lr_joints_rad: 0.02        # ... of the 16 joints
cloud_points: 1024         # complete-cloud points tested against the hand SDF
w_contact_map: 1.0         # sum over the ContactNet points of (hand's contact value - predicted value)^2
w_pen: 100.0               # summed depth (m) of object points inside the hand
w_spen: 1.0                # finger-finger keypoints closer than spen_threshold_m (as grasp synthesis and CR)
spen_threshold_m: 0.02
w_joints: 10.0             # joint-limit violation (rad)
