"""User mesh import (errors a user can act on, frame M, pieces) and the objects command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from dexgrasp_system.objects import SET_NAMES, ObjectSpec, build_object, import_mesh, object_set
from dexgrasp_system.objects.__main__ import main
from dexgrasp_system.objects.mesh_import import load_mesh_file


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path_factory.getbasetemp() / "dexgrasp_cache"))


def _box_file(tmp_path, extents, name="box.stl", offset=(0.0, 0.0, 0.0)) -> str:
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(offset)
    path = tmp_path / name
    mesh.export(path)
    return str(path)


@pytest.mark.parametrize("suffix", ["stl", "obj", "ply"])
def test_import_box_puts_frame_at_com(tmp_path, suffix):
    path = _box_file(tmp_path, [0.1, 0.05, 0.08], name=f"part.{suffix}", offset=(0.3, -0.2, 0.1))
    model = import_mesh(path, density=1000.0)
    assert model.spec.name == "part" and model.spec.family == "mesh"
    np.testing.assert_allclose(model.mesh.center_mass, 0.0, atol=1e-9)
    np.testing.assert_allclose(model.extents_m, [0.1, 0.05, 0.08], atol=1e-9)
    assert model.mass_kg == pytest.approx(1000.0 * 0.1 * 0.05 * 0.08)
    assert len(model.convex_pieces_M) >= 1
    assert np.abs(np.concatenate(model.convex_pieces_M)).max() < 0.06  # pieces moved with the mesh


def test_import_millimetres_with_scale(tmp_path):
    path = _box_file(tmp_path, [100.0, 50.0, 30.0])  # a box exported in mm
    with pytest.raises(ValueError, match=r"millimetres.*scale=0\.001"):
        import_mesh(path)
    model = import_mesh(path, scale=0.001, mass_kg=0.25)
    np.testing.assert_allclose(model.extents_m, [0.1, 0.05, 0.03], atol=1e-9)
    assert model.mass_kg == 0.25


def test_import_spec_rebuilds_through_build_object(tmp_path):
    path = _box_file(tmp_path, [100.0, 50.0, 30.0])
    model = import_mesh(path, name="my_box", scale=0.001)
    again = build_object(ObjectSpec.from_json(model.spec.to_json()))
    np.testing.assert_array_equal(again.mesh.vertices, model.mesh.vertices)


def test_import_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        import_mesh(tmp_path / "nope.stl")


def test_import_open_mesh_is_not_watertight(tmp_path):
    mesh = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    mesh.update_faces(np.arange(len(mesh.faces)) >= 2)  # delete one side: an open box
    path = tmp_path / "open.stl"
    mesh.export(path)
    with pytest.raises(ValueError, match="not watertight.*fill_holes"):
        import_mesh(path)


def test_import_too_small_and_too_large(tmp_path):
    with pytest.raises(ValueError, match="too small"):
        import_mesh(_box_file(tmp_path, [0.005, 0.005, 0.005], name="tiny.stl"))
    with pytest.raises(ValueError, match="too large for an Allegro hand"):
        import_mesh(_box_file(tmp_path, [1.0, 0.2, 0.2], name="huge.stl"))


def test_import_two_bodies(tmp_path):
    a = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    b = a.copy()
    b.apply_translation([0.1, 0.0, 0.0])
    path = tmp_path / "two.stl"
    trimesh.util.concatenate([a, b]).export(path)
    with pytest.raises(ValueError, match="2 separate bodies"):
        import_mesh(path)


@pytest.mark.parametrize("name, content", [
    ("garbage.stl", b"\x00\x01solid? not really" * 7 + b"\xff" * 3),
    ("garbage.obj", b"this is not\nan obj file\nf 1 2 x\n"),
    ("empty.ply", b""),
])
def test_import_corrupt_file(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError, match=str(path.name)):
        import_mesh(path)


def test_import_unsupported_format_and_bad_scale(tmp_path):
    path = tmp_path / "model.txt"
    path.write_text("hello")
    with pytest.raises(ValueError, match="unsupported mesh format"):
        import_mesh(path)
    with pytest.raises(ValueError, match="scale"):
        import_mesh(_box_file(tmp_path, [0.1, 0.1, 0.1]), scale=-1.0)


def test_import_inside_out_mesh_is_flipped(tmp_path):
    mesh = trimesh.creation.box(extents=[0.1, 0.06, 0.04])
    mesh.invert()
    path = tmp_path / "inverted.ply"
    mesh.export(path)
    model = import_mesh(path)
    assert model.mesh.volume == pytest.approx(0.1 * 0.06 * 0.04)


def test_cli_list_json():
    out = subprocess.run([sys.executable, "-m", "dexgrasp_system.objects", "list", "--json"], check=True,
                         capture_output=True, text=True, timeout=120).stdout
    counts = json.loads(out)
    assert list(counts) == list(SET_NAMES)
    assert counts == {name: len(object_set(name)) for name in SET_NAMES}


def test_cli_show_and_unknown_name(capsys):
    assert main(["show", "metal_mug", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["spec"]["name"] == "metal_mug" and info["mass_kg"] == pytest.approx(0.12)
    assert info["convex_pieces"] > 20
    assert main(["show", "metal_mugg"]) == 2
    assert "did you mean metal_mug" in capsys.readouterr().err
    assert main(["list"]) == 0
    assert "egad_like" in capsys.readouterr().out


_TETRA_FACES = "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


@pytest.mark.parametrize("vertices, match", [
    # a NaN vertex is reported as such, not as the broken surface trimesh leaves after dropping it
    ("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv nan 0 0.05\n", "1 vertices with NaN.*vertex 4"),
    # a file in millimetres: the hint names the command-line flag too
    ("v 0 0 0\nv 50 0 0\nv 0 50 0\nv 0 0 50\n", "--mesh-scale 0.001"),
])
def test_bad_vertices_are_named_with_their_fix(tmp_path, vertices, match):
    f = tmp_path / "tetra.obj"
    f.write_text(vertices + _TETRA_FACES)
    with pytest.raises(ValueError, match=match):
        load_mesh_file(f)


def test_view_refuses_an_unknown_object_with_exit_2(capsys):
    from dexgrasp_system.view import parse_args

    with pytest.raises(SystemExit) as e:
        parse_args(["--object", "nonexistent"])
    assert e.value.code == 2 and "no object named 'nonexistent'" in capsys.readouterr().err
