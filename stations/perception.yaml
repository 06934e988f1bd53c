# Segmentation of the station's point cloud (in W) into the object cloud (in O).
# Schema and checks: dexgrasp_system/perception/segmentation.py (SegmentationConfig).
# Units: metres and degrees. W: world, +z up, the table top is z = 0.

# Workspace box in W, [x, y, z]: points outside are dropped before anything else. It must contain
# the table top around the object (the plane fit needs it) and exclude the robot base. Its top reaches
# above any object the station takes: the robot's own points (the hand hangs over the table from
# z = 0.24 m at its home pose) are removed before this by the self-filter (station/self_filter.py).
# A top at 0.23 m, as before, cut the last 2 cm off the 25 cm pringles and bleach_cleanser.
crop_min_W: [0.20, -0.35, -0.03]
crop_max_W: [0.90, 0.35, 0.45]

# The station's self-filter: camera points within this distance of the robot's collision shapes (its
# URDFs' spheres, boxes and cylinders, at the measured joint state) are the robot's, not the object's.
robot_margin_m: 0.015

# Table plane (open3d RANSAC segment_plane).
plane_distance_threshold_m: 0.004  # inlier distance; points nearer than this above the plane are dropped too
plane_ransac_n: 3  # points per RANSAC hypothesis
plane_num_iterations: 500  # RANSAC iterations
plane_max_tilt_deg: 10.0  # the plane normal must lie within this angle of +z of W
plane_min_inliers: 500  # fewer inliers than this: "no table plane found"
table_z_W: 0.0  # expected height of the table top in W
table_z_tolerance_m: 0.03  # the fitted plane must pass within this of table_z_W under the crop centre

# Clustering of the points above the table (open3d cluster_dbscan).
dbscan_eps_m: 0.012  # neighbourhood radius
dbscan_min_points: 10  # neighbours for a core point

# Choosing the object cluster.
min_object_points: 100  # a smaller cluster is not an object (object not visible / too far)
ambiguity_ratio: 0.8  # without a hint, fail when the second-largest cluster has >= this fraction of the largest

# Output cloud in O.
num_points: 2048  # points after resampling
sampling_method: fps  # fps | random (perception.sampling.resample)
random_seed: 0  # of the resampling and RANSAC RNG when none is passed in
