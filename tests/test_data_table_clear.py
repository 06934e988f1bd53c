"""Held grasps that leave room for a table (data/table_clear.py): known answers for hands above and below an
object's base, the view-source wrapper that trains the generators on them, and bad input."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from dexgrasp_system.data.table_clear import TableClearSource, main, table_clear_mask
from dexgrasp_system.grasp.frames import rigid_transform_to_grasp
from dexgrasp_system.objects import ObjectSpec, build_object
from dexgrasp_system.planning.ik_config import load_ik_config
from dexgrasp_system.train.config import TrainConfig

BOX = ObjectSpec(name="table_clear_box", family="box", params={"size": [0.06, 0.06, 0.12]})
DOWN = RotationMatrix.MakeYRotation(np.pi / 2)  # +x of H (the approach) along -z of M: palm down, from above
Q_OPEN = np.asarray(load_ik_config().pregrasp_q_allegro)


@pytest.fixture(scope="module")
def box():
    return build_object(BOX)


def _grasps(box):
    """From above, 10 cm over the top; the same hand sunk to 2 cm above the base (the fingers, ~10 cm long,
    reach far below it); from above again, 20 cm over the top."""
    (_, _, z_lo), (_, _, z_hi) = box.mesh.bounds
    return np.stack([rigid_transform_to_grasp(RigidTransform(DOWN, [0.0, 0.0, z]), Q_OPEN)
                     for z in (z_hi + 0.10, z_lo + 0.02, z_hi + 0.20)])


def test_a_hand_over_the_top_clears_the_table_and_one_at_the_base_does_not(box):
    g = _grasps(box)
    assert list(table_clear_mask(box, g)) == [True, False, True]
    # The table is at the object's own base, not at z = 0 of M: the same grasps and mesh moved up 1 m agree.
    lifted = dc.replace(box, mesh=box.mesh.copy().apply_translation([0.0, 0.0, 1.0]))
    g_up = g.copy()
    g_up[:, 2] += 1.0
    assert list(table_clear_mask(lifted, g_up)) == [True, False, True]
    assert table_clear_mask(box, np.zeros((0, 25))).shape == (0,)
    with pytest.raises(ValueError, match=r"shape \(N, 25\)"):
        table_clear_mask(box, np.zeros((3, 24)))


@dc.dataclass(frozen=True)
class _Grasps:
    name: str
    spec: ObjectSpec
    grasps_M: np.ndarray
    labels: np.ndarray


class _Source:
    object_names = ["table_clear_box"]

    def __init__(self, g):
        self.g, self.calls = g, 0

    def object_grasps(self, key):
        self.calls += 1
        return _Grasps("table_clear_box", BOX, self.g, np.array([True, True, False]))


def test_the_wrapped_source_keeps_only_positives_that_clear_the_table(box):
    src = _Source(_grasps(box))
    wrapped = TableClearSource(src)
    og = wrapped.object_grasps("table_clear_box")
    assert list(og.labels) == [True, False, False]  # the negative stays negative though it clears the table
    assert list(src.object_grasps(0).labels) == [True, True, False]  # the source itself is left as it was
    assert wrapped.object_names == src.object_names and wrapped.object_grasps(0) is og  # computed once


def test_table_clear_is_for_the_generators_and_bad_data_is_a_clear_error(tmp_path, capsys):
    assert TrainConfig(model="sampler", table_clear=True).table_clear
    with pytest.raises(ValueError, match="for the generators"):
        TrainConfig(model="evaluator", table_clear=True)
    from dexgrasp_system.train.__main__ import configs, parse_args

    by_kind = {c.model: c for c in configs(parse_args(["--model", "all", "--table-clear"]))}
    assert by_kind["sampler"].table_clear and by_kind["ffhnet"].table_clear
    assert not by_kind["evaluator"].table_clear and not by_kind["ffhnet-evaluator"].table_clear
    assert not any(c.table_clear for c in configs(parse_args(["--model", "all"])))
    assert main(["--data", str(tmp_path), "--sets", "train"]) == 2
    assert "no valid shards" in capsys.readouterr().err
    assert main(["--sets", "train", "--sources", "nope"]) == 2
    assert "unknown grasp sources ['nope']" in capsys.readouterr().err
