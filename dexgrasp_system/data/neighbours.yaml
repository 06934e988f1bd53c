# data.neighbours: small random steps around the sampler's own grasps (data.sampled), labelled under strict, so
# that the DexEvaluator learns what a few millimetres do to a grasp. ESR moves grasps by such steps and keeps what
# the evaluator scores best; the evaluator trained without them ranks a sample's neighbours almost blindly
# (tools/esr_headroom_probe.py, bench_results/esr_headroom.md). Version-bump when a value's meaning changes.
version: 1
# One neighbour per entry, per sampled grasp: x + U(-delta, delta)^25 on the normalised grasp (ESR's proposal;
# 0.01 is 2 mm of hand position per axis, 0.01 of rot6d, 0.5 % of each joint's range), rot6d re-orthonormalised
# and joints clipped to their limits after. The two scales bracket where the probe found headroom.
deltas: [0.01, 0.03]
seed: 0
