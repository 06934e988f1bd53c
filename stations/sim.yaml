# The simulated station: Panda + mount + Allegro on a table, one object, one Azure Kinect.
# Units: metres, radians, kilograms, seconds. Every field is documented in
# dexgrasp_system/station/scenario.py.
directives: models/franka_allegro/panda_allegro.dmd.yaml
gains: controllers/sim_gains.yaml
time_step: 0.001
discrete_contact_approximation: sap
contact_model: point
sap_near_rigid_threshold: 0.0  # SAP's beta: Drake's 1.0 softens the fingertip contacts artificially (scenario.py)
contact_protocol: strict  # the hand and the object get this grasp-trial protocol's contact material (sim/contact.py)
camera:
  name: camera0
  p_WC: [1.25, -0.55, 0.75]
  p_WT: [0.55, 0.0, 0.05]
object:
  name: box
  size: [0.06, 0.09, 0.16]
  mass: 0.4
  p_WO: [0.55, 0.0]
  yaw_deg: 0.0
  rgba: [0.85, 0.55, 0.1, 1.0]
random_seed: 0
