"""Partial-view point clouds: the open3d depth renderer (checked against Drake's), noise, resampling, views."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, look_at
from dexgrasp_system.perception.noise import DepthNoise, apply_depth_noise, edge_mask
from dexgrasp_system.perception.render import render_depth
from dexgrasp_system.perception.sampling import farthest_point_indices, resample
from dexgrasp_system.perception.views import View, render_view, render_views, sample_camera_poses

CAM = AZURE_KINECT_NFOV
BOX_SIZE = (0.2, 0.15, 0.1)


def _box():
    return trimesh.creation.box(extents=BOX_SIZE)


def _meshes():
    return {"box": _box(), "icosphere": trimesh.creation.icosphere(subdivisions=3, radius=0.06),
            "cylinder": trimesh.creation.cylinder(radius=0.04, height=0.15, sections=48)}


def _scene(mesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene


def _closest(mesh, p_MP):
    """Distance from each point to the mesh surface and the normal of the closest triangle."""
    import open3d as o3d

    query = o3d.core.Tensor(np.asarray(p_MP, np.float32))
    scene = _scene(mesh)
    closest = scene.compute_closest_points(query)
    return scene.compute_distance(query).numpy(), closest["primitive_normals"].numpy()


def _points_M(view: View) -> np.ndarray:
    return view.p_OP @ view.X_MO[:3, :3].T + view.X_MO[:3, 3]


def _drake_box_depth(X_WB, X_WC) -> np.ndarray:
    """Drake's RenderEngineVtk depth image of the box at X_WB, seen by the Kinect model at X_WC."""
    from pydrake.geometry import Box, MakeRenderEngineVtk, RenderEngineVtkParams
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.sensors import RgbdSensor

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.RegisterVisualGeometry(plant.world_body(), X_WB, Box(*BOX_SIZE), "box", np.array([0.6, 0.6, 0.6, 1.0]))
    plant.Finalize()
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), X_WC, CAM.drake_depth_camera("vtk")))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    image = sensor.depth_image_32F_output_port().Eval(sensor.GetMyContextFromRoot(context))
    depth = np.array(image.data, dtype=np.float32).reshape(CAM.height, CAM.width)
    depth[~np.isfinite(depth)] = np.nan  # Drake: +inf beyond range, 0 too near
    depth[(depth < CAM.min_depth_m) | (depth > CAM.max_depth_m)] = np.nan
    return depth


# ---------------------------------------------------------------- renderer


def test_open3d_depth_matches_drake_vtk():
    from pydrake.math import RigidTransform, RollPitchYaw

    X_WB = RigidTransform(RollPitchYaw(0.1, -0.2, 0.6), [0.05, -0.03, 0.02])  # B: the box's frame, = M
    box = _box()
    for p_WC in ([0.5, -0.4, 0.45], [-0.3, 0.6, 0.7]):
        X_WC = look_at(p_WC, [0.01, 0.02, 0.0])
        depth_drake = _drake_box_depth(X_WB, X_WC)
        depth_o3d = render_depth(box.vertices, box.faces, X_WB.inverse() @ X_WC)
        valid_drake, valid_o3d = np.isfinite(depth_drake), np.isfinite(depth_o3d)
        both = valid_drake & valid_o3d
        assert both.sum() > 5000
        # Silhouettes: pixels valid in only one image are rare (a pixel centre right on an edge).
        assert (valid_drake ^ valid_o3d).sum() < 0.01 * both.sum()
        diff = np.abs(depth_drake - depth_o3d)[both]
        assert np.mean(diff < 1e-3) > 0.99 and np.percentile(diff, 99) < 1e-4
        # Back-projected with the one camera model, the clouds coincide.
        p_drake, p_o3d = CAM.depth_to_points_C(depth_drake), CAM.depth_to_points_C(depth_o3d)
        for a, b in ((p_drake, p_o3d), (p_o3d, p_drake)):
            nn = cKDTree(a).query(b)[0]
            assert np.mean(nn < 1e-3) > 0.99
        # And they lie on the box: back-projection and both renderers share the pixel convention.
        X_BC = (X_WB.inverse() @ X_WC).GetAsMatrix4()
        dist, _ = _closest(box, p_drake @ X_BC[:3, :3].T + X_BC[:3, 3])
        assert np.percentile(dist, 99) < 1e-4


def test_depth_is_z_not_ray_length():
    # A plane z = 0 in M, 1 m in front of a camera looking straight down -z of M.
    quad_M = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]], dtype=np.float64)
    quad_faces = np.array([[0, 1, 2], [0, 2, 3]])
    X_MC = np.eye(4)
    X_MC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_MC[:3, 3] = [0, 0, 1.0]
    depth = render_depth(quad_M, quad_faces, X_MC)
    assert depth.shape == (CAM.height, CAM.width) and depth.dtype == np.float32
    assert np.all(np.isfinite(depth))
    assert np.abs(depth - 1.0).max() < 1e-5  # ray lengths would reach 1/cos(37.5°) = 1.26 at the corners


def test_render_depth_range_window_and_inputs():
    box = _box()
    X_MC = look_at([0.6, 0.0, 0.3], [0, 0, 0])
    depth = render_depth(box.vertices, box.faces, X_MC)
    p_MC = X_MC.translation()
    full = render_depth(box.vertices, box.faces, X_MC, extra_meshes=[
        (np.array([[-5, -5, -0.05], [5, -5, -0.05], [5, 5, -0.05], [-5, 5, -0.05]]), np.array([[0, 1, 2], [0, 2, 3]]))])
    on_box = np.isfinite(depth)
    assert np.allclose(depth[on_box], full[on_box])  # the table does not occlude the box
    assert np.isfinite(full).sum() > 5 * on_box.sum()  # and it fills much of the image
    # Beyond the maximum range, or nearer than the minimum: no depth.
    far = look_at(p_MC * 10, [0, 0, 0])
    assert np.all(np.isnan(render_depth(box.vertices, box.faces, far)))
    near = look_at([0.3, 0.0, 0.1], [0, 0, 0])
    assert np.all(np.isnan(render_depth(box.vertices, box.faces, near)))
    # Behind the camera: the window falls back to the whole image and still sees nothing.
    away = look_at([0.6, 0.0, 0.3], [1.2, 0.0, 0.6])
    assert np.all(np.isnan(render_depth(box.vertices, box.faces, away)))
    with pytest.raises(ValueError, match="vertices"):
        render_depth(box.vertices[:, :2], box.faces, X_MC)
    with pytest.raises(ValueError, match="faces"):
        render_depth(box.vertices, box.faces + 100, X_MC)
    with pytest.raises(ValueError, match="4x4"):
        render_depth(box.vertices, box.faces, np.eye(3))


# ---------------------------------------------------------------- resampling


def test_resample_sizes_and_replacement(rng):
    points = rng.normal(size=(5000, 3))
    for method in ("fps", "random"):
        out = resample(points, 2048, method=method, rng=rng)
        assert out.shape == (2048, 3)
        assert len(np.unique(out, axis=0)) == 2048  # enough points: no duplicates
        few = points[:100]
        out = resample(few, 2048, method=method, rng=rng)
        assert out.shape == (2048, 3)
        assert len(np.unique(out, axis=0)) == 100  # all kept, the rest duplicated
    assert np.array_equal(resample(points, 512, "fps", np.random.default_rng(3)),
                          resample(points, 512, "fps", np.random.default_rng(3)))


def test_fps_spreads_points(rng):
    points = rng.uniform(-0.1, 0.1, size=(30000, 3))
    idx = farthest_point_indices(points, 2048, start_index=7)
    assert idx[0] == 7 and len(np.unique(idx)) == 2048
    # Each FPS pick is the point farthest from those already picked (checked for the first few).
    for k in range(1, 6):
        d = np.linalg.norm(points[:, None] - points[idx[:k]][None], axis=2).min(axis=1)
        assert d[idx[k]] == pytest.approx(d.max(), rel=1e-4)
    # FPS keeps points apart; uniform random sampling puts some nearly on top of each other.
    for seed in range(3):
        gen = np.random.default_rng(seed)
        fps_gap = cKDTree(fps := resample(points, 2048, "fps", gen)).query(fps, k=2)[0][:, 1]
        rnd_gap = cKDTree(rnd := resample(points, 2048, "random", gen)).query(rnd, k=2)[0][:, 1]
        assert fps_gap.min() > 3 * rnd_gap.min() and fps_gap.mean() > rnd_gap.mean()


def test_resample_rejects_bad_input(rng):
    with pytest.raises(ValueError, match="empty"):
        resample(np.zeros((0, 3)), 2048, rng=rng)
    with pytest.raises(ValueError, match="NaN"):
        resample(np.array([[0.0, np.nan, 0.0], [1.0, 1.0, 1.0]]), 2, rng=rng)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        resample(np.zeros((10, 2)), 5, rng=rng)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        resample(np.zeros(30), 5, rng=rng)
    with pytest.raises(ValueError, match="method"):
        resample(np.zeros((10, 3)), 5, method="voxel", rng=rng)
    with pytest.raises(ValueError, match="Generator"):
        resample(np.zeros((10, 3)), 5)
    with pytest.raises(ValueError, match="n="):
        farthest_point_indices(np.zeros((10, 3)), 11)


# ---------------------------------------------------------------- noise


def _plane_depth(z=1.0):
    depth = np.full((CAM.height, CAM.width), np.nan, dtype=np.float32)
    depth[100:400, 150:500] = z
    return depth


def test_depth_noise_statistics_match_sigma():
    noise = DepthNoise(edge_dropout_prob=0.0, flying_pixel_prob=0.0)
    assert 0.001 < noise.sigma(1.0) < 0.005  # a few mm at 1 m
    assert noise.sigma(3.0) > noise.sigma(1.0) > noise.sigma(0.5)
    clean = _plane_depth(1.0)
    noisy = apply_depth_noise(clean, noise, np.random.default_rng(0))
    valid = np.isfinite(clean)
    assert np.array_equal(np.isfinite(noisy), valid)
    err = (noisy - clean)[valid]
    assert abs(err.mean()) < 1e-4
    assert err.std() == pytest.approx(noise.sigma(1.0), rel=0.05)
    assert np.abs(err).max() < 10 * noise.sigma(1.0)
    # Deterministic for a seed; off means untouched.
    assert np.array_equal(noisy, apply_depth_noise(clean, noise, np.random.default_rng(0)), equal_nan=True)
    for off in (None, DepthNoise(enabled=False)):
        assert np.array_equal(apply_depth_noise(clean, off, np.random.default_rng(0)), clean, equal_nan=True)


def test_edge_dropout_and_flying_pixels():
    clean = _plane_depth(1.0)
    clean[200:300, 250:350] = 0.8  # a step: an occlusion boundary inside the plane
    edges = edge_mask(clean, 0.02)
    interior = np.isfinite(clean) & ~edges
    assert edges[99:101, 150:500].any() and edges[199:201, 250:350].all()  # silhouette and step
    noise = DepthNoise(sigma_min_m=0.0, sigma_quadratic_m_per_m2=0.0, edge_dropout_prob=0.5, flying_pixel_prob=0.3)
    noisy = apply_depth_noise(clean, noise, np.random.default_rng(1))
    dropped = edges & np.isnan(noisy)
    assert 0.4 < dropped.sum() / edges.sum() < 0.6
    assert np.isfinite(noisy[interior]).all() and np.array_equal(noisy[interior], clean[interior])
    moved = edges & np.isfinite(noisy) & (noisy != clean)
    assert 0.2 < moved.sum() / edges.sum() < 0.4
    # At the step, flying pixels lie between the foreground (0.8) and the background (1.0).
    step = np.zeros_like(moved)
    step[195:305, 245:355] = moved[195:305, 245:355]
    assert step.any() and np.all((noisy[step] >= 0.8 - 1e-6) & (noisy[step] <= 1.0 + 1e-6))


def test_depth_noise_validates():
    with pytest.raises(ValueError, match="edge_dropout_prob"):
        DepthNoise(edge_dropout_prob=1.5)
    with pytest.raises(ValueError, match="sigma_min_m"):
        DepthNoise(sigma_min_m=-0.001)
    with pytest.raises(ValueError, match="must be <= 1"):
        DepthNoise(edge_dropout_prob=0.7, flying_pixel_prob=0.7)
    with pytest.raises(ValueError, match="image"):
        apply_depth_noise(np.zeros(10), DepthNoise(), np.random.default_rng(0))


# ---------------------------------------------------------------- views


def test_sample_camera_poses():
    poses = sample_camera_poses(20, np.random.default_rng(0), distance_range_m=(0.5, 0.9),
                                elevation_range_deg=(10, 70), target_jitter_m=0.02)
    again = sample_camera_poses(5, np.random.default_rng(0), distance_range_m=(0.5, 0.9))
    assert all(np.array_equal(a, b) for a, b in zip(poses[:5], again, strict=True))
    for X_MC in poses:
        R_MC, p_MC = X_MC[:3, :3], X_MC[:3, 3]
        assert np.allclose(R_MC.T @ R_MC, np.eye(3)) and np.linalg.det(R_MC) > 0
        assert 0.4 < np.linalg.norm(p_MC) < 1.0
        elevation = np.degrees(np.arcsin(p_MC[2] / np.linalg.norm(p_MC)))
        assert 5 < elevation < 75
        assert abs(R_MC[2, 0]) < 1e-9 and R_MC[2, 1] < 0  # no roll; image down points down
        # The optical axis passes within a few jitters of the object origin.
        miss = np.linalg.norm(np.cross(R_MC[:, 2], -p_MC))
        assert miss < 0.1
    with pytest.raises(ValueError, match="elevation"):
        sample_camera_poses(3, np.random.default_rng(0), elevation_range_deg=(10, 90))
    with pytest.raises(ValueError, match="distance"):
        sample_camera_poses(3, np.random.default_rng(0), distance_range_m=(0.0, 0.9))


@pytest.mark.parametrize("name", ["box", "icosphere", "cylinder"])
def test_views_lie_on_the_visible_surface(name):
    mesh = _meshes()[name]
    views = render_views(mesh.vertices, mesh.faces, num_views=4, seed=0)
    assert len(views) == 4
    for view in views:
        assert view.p_OP.shape == (2048, 3) and view.p_OP.dtype == np.float32
        assert np.allclose(view.X_MO[:3, :3], view.X_MC[:3, :3])  # O's axes are C's
        # FPS spreads points evenly over the surface, not per pixel, so its mean drifts a little from 0.
        radius = np.linalg.norm(view.p_OP, axis=1).max()
        assert np.linalg.norm(view.p_OP.mean(axis=0)) < 0.15 * radius
        p_MP = _points_M(view)
        dist, n_M = _closest(mesh, p_MP)
        assert dist.max() < 1e-3
        # Partial: only the side facing the camera is seen.
        to_camera = view.X_MC[:3, 3] - p_MP
        assert np.mean(np.einsum("ij,ij->i", n_M, to_camera) > 0) > 0.98


def test_view_origin_is_the_centroid_of_all_visible_points():
    mesh = _box()
    X_MC = look_at([0.5, 0.3, 0.4], [0, 0, 0]).GetAsMatrix4()
    view = render_view(mesh.vertices, mesh.faces, X_MC, np.random.default_rng(0), num_points=2048)
    p_CP = CAM.depth_to_points_C(render_depth(mesh.vertices, mesh.faces, X_MC))
    assert view.num_visible == len(p_CP) > 2048
    X_CO = np.linalg.inv(X_MC) @ view.X_MO
    assert np.allclose(X_CO[:3, :3], np.eye(3))
    assert np.allclose(X_CO[:3, 3], p_CP.mean(axis=0), atol=1e-9)  # p_OP had zero mean before resampling
    # Few visible points: resampled with replacement to the exact size.
    small = trimesh.creation.icosphere(subdivisions=2, radius=0.005)
    tiny = render_view(small.vertices, small.faces, look_at([0.8, 0, 0.3], [0, 0, 0]), np.random.default_rng(0),
                       min_visible_points=10)
    assert tiny.num_visible < 2048 and tiny.p_OP.shape == (2048, 3)


def test_views_are_deterministic_and_noise_is_seeded():
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.15, sections=32)
    a = render_views(mesh.vertices, mesh.faces, num_views=2, seed=5, num_points=512, noise=DepthNoise())
    b = render_views(mesh.vertices, mesh.faces, num_views=2, seed=5, num_points=512, noise=DepthNoise())
    c = render_views(mesh.vertices, mesh.faces, num_views=2, seed=6, num_points=512, noise=DepthNoise())
    for va, vb in zip(a, b, strict=True):
        assert np.array_equal(va.p_OP, vb.p_OP) and np.array_equal(va.X_MO, vb.X_MO)
        assert va.num_visible == vb.num_visible
    assert not np.allclose(a[0].X_MC, c[0].X_MC)
    # Noise moves points off the surface by millimetres, not centimetres (flying pixels aside).
    dist, _ = _closest(mesh, _points_M(a[0]))
    assert 5e-4 < np.median(dist) < 5e-3


def test_render_view_rejects_bad_input():
    mesh = _box()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="not visible"):
        render_view(mesh.vertices, mesh.faces, look_at([0.6, 0, 0.3], [1.2, 0, 0.6]), rng)
    with pytest.raises(ValueError, match="not visible"):
        render_view(mesh.vertices, mesh.faces, look_at([8.0, 0, 3.0], [0, 0, 0]), rng)
    with pytest.raises(ValueError, match="4x4"):
        render_view(mesh.vertices, mesh.faces, np.eye(3), rng)
    with pytest.raises(ValueError, match="vertices"):
        render_view(np.zeros((0, 3)), mesh.faces, np.eye(4), rng)
