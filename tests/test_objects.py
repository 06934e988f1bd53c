"""Object library: families, built models (mass, inertia, pieces), CoACD cache, and the fixed sets."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from dexgrasp_system.objects import SET_NAMES, ObjectSpec, build_object, collision, find_object, object_set
from dexgrasp_system.objects import build as build_module
from dexgrasp_system.objects.blobs import MAX_COMPLEXITY
from dexgrasp_system.objects.families import FAMILIES, FAMILY_NAMES, make_mesh, sample_params

EXTENT_RANGE_M = (0.04, 0.25)  # graspable by an Allegro hand
NON_BLOB = [f for f in FAMILY_NAMES if f != "blob"]


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    """Every test writes CoACD results to one session-wide temporary cache, never to ~/.cache."""
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path_factory.getbasetemp() / "dexgrasp_cache"))


def signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points to the mesh surface: negative inside (open3d ray casting)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def distance_outside_pieces(pieces: list[np.ndarray], points: np.ndarray) -> np.ndarray:
    """A lower bound (exact near faces) of each point's distance outside the union of convex pieces."""
    d = np.full(len(points), np.inf)
    for p in pieces:
        eq = ConvexHull(p).equations
        d = np.minimum(d, np.max(points @ eq[:, :3].T + eq[:, 3], axis=1))
    return np.maximum(d, 0.0)


def sampled_specs(family: str, n: int = 2) -> list[tuple[dict, int]]:
    """(params, seed) of the first n train objects of a family plus n fresh random samples."""
    train = [(s.params, s.seed) for s in object_set("train") if s.family == family][:n]
    rng = np.random.default_rng(7)
    return train + [(sample_params(family, rng), 100 + k) for k in range(n)]


# ---------------------------------------------------------------- families


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_meshes_are_valid_centred_solids(family):
    for params, seed in sampled_specs(family):
        mesh, pieces = make_mesh(family, params, seed)
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume, (family, params)
        assert mesh.body_count == 1 and mesh.volume > 0
        lo, hi = EXTENT_RANGE_M
        assert np.all(mesh.extents >= lo - 1e-3) and np.all(mesh.extents <= hi + 1e-3), (family, mesh.extents)
        np.testing.assert_allclose(mesh.center_mass, 0.0, atol=1e-9)
        if FAMILIES[family].convex:
            assert mesh.is_convex and len(pieces) == 1
        assert (pieces is None) == (family == "blob")


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_generation_is_deterministic(family):
    params, seed = sampled_specs(family, n=1)[0]
    a, pa = make_mesh(family, params, seed)
    b, pb = make_mesh(family, params, seed)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    if pa is not None:
        assert all(np.array_equal(x, y) for x, y in zip(pa, pb, strict=True))


def test_build_object_is_deterministic_without_its_memory_cache():
    spec = find_object("train_mug_0003")
    a = build_object(spec)
    build_module._build_procedural.cache_clear()
    b = build_object(spec)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.inertia_M, b.inertia_M)
    assert b.spec == spec


def test_seed_changes_random_structure():
    params = {"size": 0.12, "complexity": 4}
    a, _ = make_mesh("blob", params, 1)
    b, _ = make_mesh("blob", params, 2)
    assert not np.allclose(a.vertices, b.vertices)


def test_blob_complexity_grows_non_convexity():
    ratios = []
    for c in (0, MAX_COMPLEXITY):
        meshes = [make_mesh("blob", {"size": 0.12, "complexity": c}, s)[0] for s in range(3)]
        ratios.append(np.mean([m.convex_hull.volume / m.volume for m in meshes]))
    assert ratios[0] < 1.01 < 1.05 < ratios[1]


@pytest.mark.parametrize("family", NON_BLOB)
def test_given_pieces_are_convex_and_cover_the_mesh(family):
    params, seed = sampled_specs(family, n=1)[0]
    mesh, pieces = make_mesh(family, params, seed)
    for p in pieces:
        eq = ConvexHull(p).equations
        # Convex position: every vertex lies on the boundary of its own hull (no interior junk).
        assert np.all(np.max(p @ eq[:, :3].T + eq[:, 3], axis=1) > -1e-7)
    # Piece vertices lie inside or on the mesh; surface points lie in (or within 2 mm of) a piece.
    all_vertices = np.concatenate(pieces)
    assert signed_distance(mesh, all_vertices).max() < 1e-4
    surface, _ = trimesh.sample.sample_surface(mesh, 2000, seed=0)
    assert np.mean(distance_outside_pieces(pieces, surface) < 2e-3) > 0.999


@pytest.mark.parametrize("family, params, message", [
    ("box", {"size": [0.1, -0.1, 0.1]}, "size"),
    ("cylinder", {"radius": 0.03}, "height"),
    ("superquadric", {"radii": [0.05, 0.05, 0.05], "e1": 3.0, "e2": 1.0}, "exponents"),
    ("blob", {"size": 0.1, "complexity": 9}, "complexity"),
    ("mug", {"radius": 0.04, "height": 0.08, "wall": 0.03, "bottom": 0.005, "handle_reach": 0.02,
             "handle_thickness": 0.008, "handle_width": 0.01}, "wall"),
])
def test_bad_family_params_raise_naming_the_parameter(family, params, message):
    with pytest.raises(ValueError, match=message):
        make_mesh(family, params, 0)


# ---------------------------------------------------------------- build


def test_unknown_family_lists_known_families():
    with pytest.raises(ValueError, match="known families: box, cylinder"):
        build_object(ObjectSpec(name="x", family="teapot"))


def test_bad_mass_is_rejected():
    with pytest.raises(ValueError, match="mass_kg"):
        build_object(ObjectSpec(name="x", family="sphere", params={"radius": 0.04}, mass_kg=-1.0))


def test_mass_from_density_or_given():
    size = [0.1, 0.06, 0.2]
    by_density = build_object(ObjectSpec(name="b", family="box", params={"size": size}, density_kg_m3=800.0))
    assert by_density.mass_kg == pytest.approx(800.0 * np.prod(size), rel=1e-9)
    given = build_object(ObjectSpec(name="b", family="box", params={"size": size}, mass_kg=0.3))
    assert given.mass_kg == 0.3
    np.testing.assert_allclose(given.inertia_M, by_density.inertia_M * 0.3 / by_density.mass_kg, rtol=1e-12)


def _check_inertia(I: np.ndarray) -> None:
    np.testing.assert_allclose(I, I.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(I) > 0)


def test_box_inertia_matches_formula():
    x, y, z = 0.1, 0.06, 0.2
    m = 0.5
    model = build_object(ObjectSpec(name="b", family="box", params={"size": [x, y, z]}, mass_kg=m))
    _check_inertia(model.inertia_M)
    expected = m / 12 * np.diag([y**2 + z**2, x**2 + z**2, x**2 + y**2])  # solid cuboid about its centre
    np.testing.assert_allclose(model.inertia_M, expected, rtol=1e-9, atol=1e-15)


def test_cylinder_inertia_matches_formula():
    r, h, m = 0.035, 0.2, 0.4
    model = build_object(ObjectSpec(name="c", family="cylinder", params={"radius": r, "height": h}, mass_kg=m))
    _check_inertia(model.inertia_M)
    Ixx = m * (3 * r**2 + h**2) / 12  # solid cylinder about its centre, axis z
    expected = np.diag([Ixx, Ixx, m * r**2 / 2])
    np.testing.assert_allclose(model.inertia_M, expected, rtol=5e-3, atol=1e-9)  # 64-gon vs circle


def test_inertia_of_composite_is_symmetric_positive_definite():
    _check_inertia(build_object(find_object("metal_mug")).inertia_M)


def test_built_models_are_independent_copies():
    spec = find_object("sugar_box")
    a = build_object(spec)
    a.mesh.apply_translation([1.0, 0.0, 0.0])
    a.convex_pieces_M[0] += 1.0
    b = build_object(spec)
    np.testing.assert_allclose(b.mesh.center_mass, 0.0, atol=1e-9)
    assert np.abs(b.convex_pieces_M[0]).max() < 0.2


def test_mug_pieces_leave_the_cavity_open():
    spec = find_object("metal_mug")
    model = build_object(spec)
    R, H, b = spec.params["radius"], spec.params["height"], spec.params["bottom"]
    lo = model.mesh.bounds[0]
    # The cup's axis is R in from the -x side (the handle is on +x); its cavity spans z in (b, H).
    p_MQ = np.array([[lo[0] + R, 0.0, lo[2] + (b + H) / 2]])
    assert not collision.points_in_pieces(model.convex_pieces_M, p_MQ).any()
    assert signed_distance(model.mesh, p_MQ)[0] > 0.01  # outside the mesh: inside the empty cup
    assert collision.points_in_pieces([model.mesh.vertices], p_MQ).all()  # but the convex hull would fill it


def test_goblet_bowl_stays_open():
    spec = find_object("goblet")
    model = build_object(spec)
    top = model.mesh.bounds[1][2]
    p_MQ = np.array([[0.0, 0.0, top - spec.params["bowl_height"] / 2]])
    assert not collision.points_in_pieces(model.convex_pieces_M, p_MQ).any()
    assert collision.points_in_pieces([model.mesh.vertices], p_MQ).all()


# ---------------------------------------------------------------- CoACD


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=[0.10, 0.03, 0.03])
    b = trimesh.creation.box(extents=[0.03, 0.03, 0.08])
    b.apply_translation([0.035, 0.0, 0.025])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_coacd_cache_is_written_and_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path))
    mesh = _l_shape()
    pieces = collision.decompose(mesh)
    files = list((tmp_path / "coacd").glob("*.npz"))
    assert len(files) == 1 and files[0].stem == collision.cache_key(mesh, collision.COACD_PARAMS)
    assert not list((tmp_path / "coacd").glob("*.tmp"))  # written atomically, nothing left over
    assert len(pieces) >= 2  # an L is not convex

    def fail(*args, **kwargs):
        raise AssertionError("CoACD ran although the result was cached")

    monkeypatch.setattr(collision, "_run_coacd", fail)
    again = collision.decompose(mesh)
    assert all(np.array_equal(x, y) for x, y in zip(pieces, again, strict=True))


def test_coacd_failure_falls_back_to_the_hull(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path))

    def fail(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(collision, "_run_coacd", fail)
    mesh = _l_shape()
    with caplog.at_level(logging.WARNING, logger=collision.__name__):
        pieces = collision.decompose(mesh)
    assert len(pieces) == 1 and "convex hull" in caplog.text
    assert not list(tmp_path.glob("coacd/*.npz"))  # a fallback is not cached


def test_blob_model_gets_coacd_pieces_covering_it():
    spec = find_object("egad_4_3")
    assert spec.params["complexity"] == 4
    model = build_object(spec)
    assert len(model.convex_pieces_M) >= 2
    surface, _ = trimesh.sample.sample_surface(model.mesh, 2000, seed=0)
    assert np.mean(distance_outside_pieces(model.convex_pieces_M, surface) < 2e-3) > 0.99
    assert signed_distance(model.mesh, np.concatenate(model.convex_pieces_M)).max() < 1e-3


# ---------------------------------------------------------------- sets


def test_set_sizes_and_names():
    sizes = {name: len(object_set(name)) for name in SET_NAMES}
    assert sizes["train"] >= 500 and sizes["test"] >= 100
    assert sizes["egad_like"] == 49 and sizes["ycb_like"] == 9
    assert [s.name for s in object_set("ycb_like")] == ["cracker_box", "sugar_box", "mustard_bottle",
                                                        "bleach_cleanser", "spray_bottle", "metal_mug", "goblet",
                                                        "toy_plane", "pringles"]
    assert {s.name for s in object_set("egad_like")} == {f"egad_{c}_{k}" for c in range(7) for k in range(7)}
    for name in SET_NAMES:
        names = [s.name for s in object_set(name)]
        assert len(set(names)) == len(names)


def test_random_sets_cover_all_families_and_complexities():
    for name in ("train", "test"):
        specs = object_set(name)
        counts = {f: sum(s.family == f for s in specs) for f in FAMILY_NAMES}
        assert min(counts.values()) >= (30 if name == "train" else 6), counts
        assert {s.params["complexity"] for s in specs if s.family == "blob"} == set(range(MAX_COMPLEXITY + 1))
        assert all(s.name.startswith(f"{name}_{s.family}_") for s in specs)
    egad = object_set("egad_like")
    assert all(s.family == "blob" for s in egad)
    assert sorted(s.params["complexity"] for s in egad) == sorted(list(range(7)) * 7)


def test_sets_are_disjoint():
    sets = {name: object_set(name) for name in ("train", "test", "egad_like")}
    for a in sets:
        for b in sets:
            if a < b:
                assert not {s.seed for s in sets[a]} & {s.seed for s in sets[b]}, (a, b)
                assert not {s.name for s in sets[a]} & {s.name for s in sets[b]}, (a, b)
                assert not {s.to_json() for s in sets[a]} & {s.to_json() for s in sets[b]}, (a, b)


def test_sets_are_identical_on_every_call_and_safe_to_mutate():
    first = [s.to_json() for s in object_set("train")]
    object_set("train")[0].params["size"][0] = 99.0
    find_object("train_box_0000").params["size"][0] = 99.0
    assert [s.to_json() for s in object_set("train")] == first
    assert ObjectSpec.from_json(first[0]) == object_set("train")[0]


def test_find_object_hints_at_close_names():
    assert find_object("pringles").family == "cylinder"
    with pytest.raises(ValueError, match="did you mean metal_mug"):
        find_object("metal_mugg")


# FACTS section 7: (object, extents (m) as built: x, y, z with z up, mass kg, tolerance m).
YCB_FACTS = [
    ("cracker_box", (0.16, 0.07, 0.21), 0.411, 2e-3),
    ("sugar_box", (0.09, 0.044, 0.175), 0.514, 2e-3),
    ("mustard_bottle", (0.095, 0.058, 0.19), 0.603, 2e-3),
    ("bleach_cleanser", (0.10, 0.065, 0.25), 1.131, 2e-3),
    ("spray_bottle", (0.10, 0.07, 0.25), 0.40, 1e-2),
    ("metal_mug", (None, 0.08, 0.08), 0.12, 2e-3),  # x includes the handle
    ("goblet", (0.08, 0.08, 0.17), 0.20, 2e-3),
    ("toy_plane", (0.20, 0.20, 0.06), 0.10, 1e-2),
    ("pringles", (0.075, 0.075, 0.25), 0.20, 2e-3),
]


@pytest.mark.parametrize("name, extents, mass, tol", YCB_FACTS)
def test_ycb_like_sizes_and_masses_match_facts(name, extents, mass, tol):
    model = build_object(find_object(name))
    assert model.mass_kg == pytest.approx(mass)
    for got, want in zip(model.extents_m, extents, strict=True):
        if want is not None:
            assert got == pytest.approx(want, abs=tol), (name, model.extents_m)
    assert model.mesh.is_volume
    if name == "metal_mug":
        assert 0.09 < model.extents_m[0] < 0.13  # the handle sticks out on +x


@pytest.mark.slow
@pytest.mark.parametrize("set_name", SET_NAMES)
def test_every_set_object_generates_a_valid_solid(set_name):
    """All objects of a set (geometry only, no CoACD): about 10 s for train."""
    lo, hi = EXTENT_RANGE_M
    for spec in object_set(set_name):
        mesh, _ = make_mesh(spec.family, spec.params, spec.seed)
        assert mesh.is_volume and mesh.body_count == 1, spec.name
        assert np.all(mesh.extents >= lo - 1e-3) and np.all(mesh.extents <= hi + 1e-3), (spec.name, mesh.extents)
