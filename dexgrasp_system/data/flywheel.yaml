# The data flywheel's refinement (python -m dexgrasp_system.data.flywheel): the synthesis energy and filters
# of synthesis.yaml, with this shorter and colder schedule, started from the sampler's own grasps.
# Chosen on 6 train objects (box, bottle, sphere, mug, blob, convex hull; 240 sampled grasps, 74 held
# under strict): 150 iterations held 200 of them after refining, 300 iterations (step 0.0015) 197, at
# half the cost. Synthesis from random poses runs 2000 iterations at step 0.005 and temperature 18.
version: 1
iterations: 150
step_size: 0.003            # at first about 0.6 mm per step per axis (normalised units x the 0.2 m translation scale)
step_decay_every: 8         # x synthesis.yaml's step_decay (0.95) this often
starting_temperature: 1.0   # Metropolis temperature; a 1 cm summed penetration costs w_pen x 0.01 = 1
temperature_decay_every: 5  # x synthesis.yaml's temperature_decay (0.95) this often
