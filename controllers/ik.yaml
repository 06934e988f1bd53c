# Grasp feasibility IK (dexgrasp_system.planning.ik): Drake InverseKinematics solved by SNOPT for the
# 7 Panda joints, with the Allegro joints fixed. Schema: dexgrasp_system.planning.ik_config.IkConfig.
position_tolerance_m: 0.002          # |p_WH - target| per axis, m
orientation_tolerance_rad: 0.02      # angle between R_WH and the target, rad
# Grasp: hand-object pairs are filtered (the fingers are meant to touch it); every other pair
# (arm vs table/object, hand vs table, arm vs hand) keeps at least this signed distance, m.
grasp_min_distance_m: 0.005
# Pre-grasp: fingers open, H retreated along -x of H; every pair, hand-object included, m.
pregrasp_min_distance_m: 0.01
influence_distance_offset_m: 0.05    # pairs farther than bound + this are ignored by the constraint, m
pregrasp_retreat_m: 0.08             # retreat of H along -x of H (back along the approach), m
# Open hand for the pre-grasp, joint_0..joint_15 (rad): fingers straight, thumb swung out
# (joint_12 must stay >= its URDF lower limit 0.263).
pregrasp_q_allegro: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0]
# The hand carried along the approach line (planning/preshape.py): the grasp's own preshape opened at
# least this much more on the squeeze joints (0.5, then 0.9, then the open hand above; narrower ones only
# when none of those clears the cloud and the table). At the grasp the fingers then take the preshape
# (controllers/trial.yaml, preclose_s) and close. Curled fingers carried in swept into the side the camera
# does not see. 0.5 is the middle of the preshape's openings (0.2, 0.5, 0.9), taken without a sweep.
approach_min_open_rad: 0.5
pregrasp_joint_cost_weight: 1.0      # weight of |q_pre - q_grasp|^2 (rad^2), keeps the arm still
num_random_restarts: 4               # uniform seeds within the Panda joint limits, after current + home
# Stages 2 and 3 (planning/ik.py) start from the previous stage's solution, then from this many of stage 1's
# seeds (current, home, restarts, in order). 0: that solution alone. Over 5 station trials (5 objects,
# dexs-bps-esr2-dpm, 2026-12-22), every stage-2 and stage-3 success (25 of them) came from that first seed,
# while each of the 18 failures tried all 7 seeds, 40-70 ms a solve: 1.4 s of cracker_box's 1.7 s of IK.
later_stage_seeds: 0
random_seed: 0                       # of the restart RNG when none is passed in
# The solver is asked for constraints this fraction tighter than the tolerances and clearances above
# (tolerances x (1 - f), clearances x (1 + f)), so SNOPT's feasibility slack stays inside them.
solver_margin_fraction: 0.05
major_iterations_limit: 300          # SNOPT "Major iterations limit" per solve
major_feasibility_tolerance: 1.0e-6  # SNOPT "Major feasibility tolerance"
major_optimality_tolerance: 1.0e-4   # SNOPT "Major optimality tolerance"
# The station's grasp search (station/supervisor.py). Before IK, grasps whose hand (the closing target
# at the grasp; the preshape halfway back and at the pre-grasp) comes below the table plane by more
# than -this are dropped (planning/grasp_filter.py), and the approach hands that do are not used
# (planning/preshape.py), m. 0: the hand may touch the table plane but never cut it.
table_clearance_m: 0.0
# The IK search over the remaining grasps stops after this many SNOPT solves or seconds, whichever
# comes first, and reports "no feasible grasp: the IK search budget ran out".
search_budget_solves: 400
search_budget_s: 20.0
