# Dense clean positives (python -m dexgrasp_system.data.densify): small jitters of every strict-held
# grasp, kept only where they hold under `strict` too. The shards' own jitters (sigma 1 cm, 0.1 rad) are
# negatives-first and hold 11.5 % of the time; these are positives-first.
version: 1
num_per_grasp: 10        # jittered copies of each strict-held synthesised grasp
sigma_p_m: 0.004         # translation std per axis of M, metres
sigma_r_rad: 0.04        # rotation angle std about a random axis, radians
sigma_q_rad: 0.04        # per-joint std, radians (clipped to the URDF limits)
parents: synthesised     # jitter the held synthesised grasps only (`all`: every strict positive)
