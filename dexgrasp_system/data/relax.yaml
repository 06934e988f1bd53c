# Relaxed clean positives (python -m dexgrasp_system.data.relax): every strict positive with its flexion joints
# opened just enough to start clear of the object, kept where it still holds under `strict`.
# Why (tools/fidelity_probes/margin_probe.py, bench_results/fidelity_probes/margin.md): the synthesised positives
# start a median 2.65 mm inside their object, against the 5 mm that `strict` allows, so a few millimetres of a
# sampler's error take half of them over; the sampler's own failures on its training objects are almost all
# start penetration.
version: 1
open_rad: [0.025, 0.05, 0.075, 0.1]  # the openings tried on the squeeze joints (strict.yaml), least open first
target_penetration_m: 0.001          # the least opening whose start penetration is at most this is tried
sources: [synthesised, jittered]     # whose strict positives are relaxed (the generators' default sources)
