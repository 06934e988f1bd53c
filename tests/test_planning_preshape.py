"""ClearingPreshape: the approach hand is the grasp trial's preshape unless the observed cloud is in its way."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.math import RigidTransform, RotationMatrix

from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.planning.ik_config import load_ik_config
from dexgrasp_system.planning.preshape import ClearingPreshape
from dexgrasp_system.sim.protocol import load_protocol

STRICT = load_protocol("strict")
IK = load_ik_config()
X_WH = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [0.5, 0.0, 0.3])  # palm normal (+x of H) down
Q_GRASP = np.zeros(16)
Q_GRASP[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.9  # fingers curled, as around an object
Q_GRASP[[12, 14, 15]] = [1.2, 0.6, 0.6]


def _tips_W(q, fraction):
    """Fingertip centres (4, 3) in W with the hand at ``fraction`` of the way back to the pre-grasp."""
    kin = allegro_kinematics()
    X_HL = kin.forward(torch.as_tensor(q[None])).numpy()[0]
    tips = np.stack([X_HL[kin.link_index[f"link_{k}_tip"], :3, 3] for k in (3, 7, 11, 15)])
    X = X_WH.GetAsMatrix4()
    p_WH = X[:3, 3] - fraction * IK.pregrasp_retreat_m * X[:3, 0]
    return tips @ X[:3, :3].T + p_WH


def _preshape(p_WP):
    return ClearingPreshape(p_WP, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro)


def test_nothing_in_the_way_keeps_the_grasp_trials_own_preshape():
    shape = _preshape(np.array([[2.0, 2.0, 2.0], [2.1, 2.0, 2.0]]))
    hands = shape(X_WH, Q_GRASP)
    assert len(hands) == 5  # every candidate passes, most closed first
    assert np.array_equal(hands[0], STRICT.closing_targets(Q_GRASP)[0]) and shape.last_opening_rad == 0.0
    assert np.array_equal(hands[-1], np.asarray(IK.pregrasp_q_allegro))


def test_a_cloud_in_the_fingertips_path_opens_the_hand_just_enough():
    q_start = STRICT.closing_targets(Q_GRASP)[0]
    blocker = _tips_W(q_start, 0.5)  # the preshape's fingertips, halfway along the approach
    rng = np.random.default_rng(0)
    cloud = np.concatenate([b + rng.normal(0, 0.003, (40, 3)) for b in blocker])
    shape = _preshape(cloud)
    q = shape(X_WH, Q_GRASP)[0]
    assert shape.last_opening_rad is not None and shape.last_opening_rad > 0
    assert np.all(q <= q_start + 1e-12) and np.any(q < q_start - 0.1)  # only ever more open
    cands = shape.candidates(Q_GRASP)
    miss = shape.depths(X_WH, np.stack([c for _, c in cands]))
    chosen = [i for i, (e, _) in enumerate(cands) if e == shape.last_opening_rad][0]
    assert miss[0] > 0 and miss[chosen] <= 0 and np.all(miss[:chosen] > 0)


def test_a_cloud_everywhere_falls_back_to_the_widest_hands():
    g = np.linspace(-0.3, 0.3, 25)
    block = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) + [0.5, 0.0, 0.3]
    shape = _preshape(block)
    hands = shape(X_WH, Q_GRASP)
    assert np.array_equal(hands[0], np.asarray(IK.pregrasp_q_allegro)) and shape.last_opening_rad is None
    assert len(hands) == 5 and np.array_equal(hands[-1], STRICT.closing_targets(Q_GRASP)[0])  # most open first


def test_hands_that_would_cut_the_table_on_the_way_in_are_left_out():
    from dexgrasp_system.planning.grasp_filter import TableFilter, retreated

    far = np.array([[2.0, 2.0, 2.0]])
    free = ClearingPreshape(far, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro)
    cands = np.stack([q for _, q in free.candidates(Q_GRASP)])
    floor = TableFilter((0.0, 0.0, 1.0, 0.0), IK.pregrasp_retreat_m, STRICT.closing_targets)
    X = X_WH.GetAsMatrix4()
    # Each candidate's lowest point over the approach line (the palm-down hand: curled fingers reach lowest).
    low = np.min([floor.lowest(np.broadcast_to(retreated(X, f * IK.pregrasp_retreat_m), (len(cands), 4, 4)), cands)
                  for f in (0.25, 0.5, 0.75, 1.0)], axis=0)
    assert low.max() - low.min() > 0.02
    height = (low.max() + low.min()) / 2  # a table between them: some hands clear it, some do not
    table = TableFilter((0.0, 0.0, 1.0, -height), IK.pregrasp_retreat_m, STRICT.closing_targets, clearance_m=0.005)
    hands = ClearingPreshape(far, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, table=table)(X_WH, Q_GRASP)
    expected = [q for q, lo in zip(cands, low, strict=True) if lo - height >= 0.005]
    assert 0 < len(hands) == len(expected) < len(cands)
    assert all(np.array_equal(a, b) for a, b in zip(hands, expected, strict=True))


def test_the_pre_grasp_must_keep_its_clearance():
    q_start = STRICT.closing_targets(Q_GRASP)[0]
    near = _tips_W(q_start, 1.0) + [0.0, 0.0, 0.015]  # just outside the preshape's fingertips, at the pre-grasp
    # samples=1: only the pre-grasp itself is tested (the approach would sweep the hand into these points).
    loose = ClearingPreshape(near, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, clearance_m=0.0, samples=1)
    tight = ClearingPreshape(near, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, clearance_m=0.01, samples=1)
    assert np.array_equal(loose(X_WH, Q_GRASP)[0], q_start) and loose.last_opening_rad == 0.0
    assert not any(np.array_equal(h, q_start) for h in tight(X_WH, Q_GRASP))


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="retreat_m > 0"):
        ClearingPreshape(np.zeros((1, 3)), STRICT, 0.0, IK.pregrasp_q_allegro)


def test_a_minimum_opening_puts_the_wide_hands_first_and_the_narrow_ones_last():
    shape = ClearingPreshape(np.array([[2.0, 2.0, 2.0]]), STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro,
                             min_open_rad=0.5)
    cands = shape.candidates(Q_GRASP)
    assert [e for e, _ in cands] == [0.5, 0.9, None, 0.2, 0.0]
    q_start = STRICT.closing_targets(Q_GRASP)[0]
    mask = STRICT.squeeze_mask.astype(bool)
    lo, hi = (t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))
    for e, q in cands:
        if e is not None:  # the preshape opened by e on the squeeze joints only (within the joint limits)
            np.testing.assert_array_equal(q[~mask], q_start[~mask])
            np.testing.assert_allclose(q[mask], np.clip(q_start - e, lo, hi)[mask])
    hands = shape(X_WH, Q_GRASP)  # nothing in the way: the least open of the wide hands
    assert np.array_equal(hands[0], cands[0][1]) and shape.last_opening_rad == 0.5
    assert np.array_equal(hands[-1], q_start)


def test_with_a_minimum_opening_a_table_below_still_leaves_the_narrow_hands():
    from dexgrasp_system.planning.grasp_filter import TableFilter, retreated

    far = np.array([[2.0, 2.0, 2.0]])
    wide = ClearingPreshape(far, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, min_open_rad=0.5)
    cands = wide.candidates(Q_GRASP)
    hands_all = np.stack([q for _, q in cands])
    floor = TableFilter((0.0, 0.0, 1.0, 0.0), IK.pregrasp_retreat_m, STRICT.closing_targets)
    X = X_WH.GetAsMatrix4()
    low = np.min([floor.lowest(np.broadcast_to(retreated(X, f * IK.pregrasp_retreat_m), (len(cands), 4, 4)),
                               hands_all) for f in (0.25, 0.5, 0.75, 1.0)], axis=0)
    height = (low.max() + low.min()) / 2  # some hands clear this table, some do not
    table = TableFilter((0.0, 0.0, 1.0, -height), IK.pregrasp_retreat_m, STRICT.closing_targets, clearance_m=0.005)
    shape = ClearingPreshape(far, STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, table=table,
                             min_open_rad=0.5)
    hands = shape(X_WH, Q_GRASP)
    expected = [q for q, lo in zip(hands_all, low, strict=True) if lo - height >= 0.005]  # in the tried order
    assert 0 < len(hands) == len(expected) < len(cands)
    assert all(np.array_equal(a, b) for a, b in zip(hands, expected, strict=True))


def test_a_negative_minimum_opening_is_refused():
    with pytest.raises(ValueError, match="min_open_rad >= 0"):
        ClearingPreshape(np.zeros((1, 3)), STRICT, IK.pregrasp_retreat_m, IK.pregrasp_q_allegro, min_open_rad=-0.1)


def test_iter_hands_tests_each_hand_only_when_it_is_asked_for():
    """The lazy order against the batched test of every candidate at once (the reference), and how many
    cloud tests taking only the first hand costs."""
    q_start = STRICT.closing_targets(Q_GRASP)[0]
    rng = np.random.default_rng(0)
    cloud = np.concatenate([b + rng.normal(0, 0.003, (40, 3)) for b in _tips_W(q_start, 0.5)])
    for p_WP in (cloud, np.array([[2.0, 2.0, 2.0]])):
        shape = _preshape(p_WP)
        cands = shape.candidates(Q_GRASP)
        clear = shape.depths(X_WH, np.stack([c for _, c in cands])) <= 0
        reference = [q for (_, q), c in zip(cands, clear, strict=True) if c]
        assert [h.tolist() for h in shape.iter_hands(X_WH, Q_GRASP)] == [h.tolist() for h in reference]
        calls = []
        real = shape.depths
        shape.depths = lambda X, hands, calls=calls, real=real: calls.append(len(hands)) or real(X, hands)
        first = next(shape.iter_hands(X_WH, Q_GRASP))
        assert np.array_equal(first, reference[0])
        assert calls == [1] * (int(np.argmax(clear)) + 1)  # up to the first hand that passes, one at a time
    assert int(np.argmax(clear)) == 0 and calls == [1]  # nothing in the way: one test, not five
