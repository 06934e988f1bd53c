"""What the robot looks like: the Panda's published link meshes and the Allegro's rounded visuals.

References: Drake's own parser (the visuals our URDF reader lists are the ones Drake registers) and
the arm's collision spheres, written independently from the kinematics, which must sit inside the
rtb-data meshes placed in the same link frames.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pydrake.geometry import Mesh, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system import paths, robot_models, robot_visuals
from dexgrasp_system.hand.urdf import read_urdf

needs_rtbdata = pytest.mark.skipif(robot_visuals.rtbdata_mesh_dir() is None,
                                   reason="rtb-data is not installed (a dependency: `make test` installs it)")


def _robot(dress: bool):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instances = robot_models.add_robot(plant)
    dressed = robot_visuals.dress_panda(plant, scene_graph, instances.panda) if dress else False
    plant.Finalize()
    return plant, scene_graph, instances, dressed


def _geometries(plant, scene_graph, body, role):
    inspector = scene_graph.model_inspector()
    frame = plant.GetBodyFrameIdOrThrow(body.index())
    return [g for g in inspector.GetGeometries(frame, role)]


@needs_rtbdata
def test_panda_wears_its_link_meshes_and_keeps_its_collision_spheres():
    plain, plain_sg, plain_inst, _ = _robot(dress=False)
    plant, scene_graph, instances, dressed = _robot(dress=True)
    assert dressed
    inspector = scene_graph.model_inspector()
    for link in robot_visuals.PANDA_MESH_LINKS:
        body = plant.GetBodyByName(link, instances.panda)
        for role in (Role.kIllustration, Role.kPerception):
            shapes = [inspector.GetShape(g) for g in _geometries(plant, scene_graph, body, role)]
            assert len(shapes) == 1 and isinstance(shapes[0], Mesh), f"{link}: {role} is {shapes}"
        plain_body = plain.GetBodyByName(link, plain_inst.panda)
        assert len(_geometries(plant, scene_graph, body, Role.kProximity)) == len(
            _geometries(plain, plain_sg, plain_body, Role.kProximity)), f"{link}: collision geometry changed"


@needs_rtbdata
def test_panda_meshes_sit_on_the_links_their_collision_spheres_approximate():
    plant, scene_graph, instances, _ = _robot(dress=True)
    inspector = scene_graph.model_inspector()
    files = robot_visuals.panda_mesh_files()
    for link, obj in zip(robot_visuals.PANDA_MESH_LINKS, files, strict=True):
        mesh = trimesh.load(obj, force="mesh")
        lo, hi = mesh.bounds
        assert np.all(hi - lo < 0.4) and np.all(hi - lo > 0.05), f"{link}: mesh not in metres ({hi - lo})"
        body = plant.GetBodyByName(link, instances.panda)
        for g in _geometries(plant, scene_graph, body, Role.kProximity):
            p_LS = inspector.GetPoseInFrame(g).translation()  # the sphere's centre in the link frame
            assert np.all(p_LS > lo - 0.01) and np.all(p_LS < hi + 0.01), (
                f"{link}: collision sphere at {p_LS} lies outside the mesh's box {lo}..{hi}")


def test_without_rtbdata_the_arm_keeps_its_sphere_visuals(monkeypatch):
    monkeypatch.setattr(robot_visuals, "rtbdata_mesh_dir", lambda: None)
    plant, scene_graph, instances, dressed = _robot(dress=True)
    assert dressed is False
    inspector = scene_graph.model_inspector()
    body = plant.GetBodyByName("panda_link3", instances.panda)
    shapes = [inspector.GetShape(g) for g in _geometries(plant, scene_graph, body, Role.kIllustration)]
    assert shapes and all(type(s).__name__ == "Sphere" for s in shapes)


def test_urdf_reader_lists_the_visuals_drake_registers(hand_plant):
    _, plant, scene_graph, instance = hand_plant
    model = read_urdf(paths.ALLEGRO_URDF)
    for link in model.links:
        ours = [v for v in model.visuals if v.link == link]
        body = plant.GetBodyByName(link, instance)
        theirs = _geometries(plant, scene_graph, body, Role.kIllustration)
        assert len(ours) == len(theirs), link
        kinds = sorted(type(scene_graph.model_inspector().GetShape(g)).__name__.lower() for g in theirs)
        assert sorted(v.kind for v in ours) == kinds, link


def test_allegro_looks_black_with_white_rounded_fingertips():
    model = read_urdf(paths.ALLEGRO_URDF)
    tips = [v for v in model.visuals if v.link.endswith("_tip")]
    links = [v for v in model.visuals if v.link.startswith("link_") and not v.link.endswith("_tip")]
    assert len(tips) == 4 and all(v.kind == "sphere" and v.rgba[:3].min() > 0.85 for v in tips)
    assert len(links) == 16 and all(v.kind in ("capsule", "ellipsoid") for v in links)
    assert all(v.rgba[:3].max() < 0.15 for v in links)
    assert not any(v.kind == "box" for v in model.visuals if v.link != "palm_link")


def test_urdf_reader_rejects_an_unsupported_visual(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="r"><link name="a"><visual><geometry><mesh filename="x.obj"/></geometry>'
                   "</visual></link></robot>")
    with pytest.raises(ValueError, match="link 'a' has unsupported visual 'mesh'"):
        read_urdf(bad)
