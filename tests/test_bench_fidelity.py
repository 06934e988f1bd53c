"""bench fidelity: its distances against independent references, and a stand-in generator that
returns the training positives themselves (so it must match them exactly)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexgrasp_system.bench import fidelity
from dexgrasp_system.data.loader import rigid_inverse
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.grasp.representation import make_grasps


def _grasps(p, R):
    return make_grasps(np.asarray(p, float), np.asarray(R, float), np.zeros((len(p), 16)))


def test_pose_distances_match_scipy():
    rng = np.random.default_rng(0)
    Ra, Rb = Rotation.random(5, random_state=1), Rotation.random(4, random_state=2)
    pa, pb = rng.normal(size=(5, 3)) * 0.1, rng.normal(size=(4, 3)) * 0.1
    dp, ang = fidelity.pose_distances(_grasps(pa, Ra.as_matrix()), _grasps(pb, Rb.as_matrix()))
    for i in range(5):
        for j in range(4):
            assert dp[i, j] == pytest.approx(100 * np.linalg.norm(pa[i] - pb[j]), abs=1e-9)
            assert ang[i, j] == pytest.approx(np.degrees((Ra[i].inv() * Rb[j]).magnitude()), abs=1e-5)


def test_nearest_weighs_cm_against_degrees_and_leaves_one_out():
    I = np.eye(3)
    Rz = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    ref = _grasps([[0, 0, 0], [0.02, 0, 0], [0, 0, 0]], [I, I, Rz])
    # without leave-one-out a reference row is its own nearest
    cm, deg = fidelity.nearest(ref[2:], ref)
    assert cm[0] == pytest.approx(0) and deg[0] == pytest.approx(0, abs=1e-5)
    cm, deg = fidelity.nearest(ref, ref, leave_one_out=True)
    assert cm[0] == pytest.approx(2.0)  # origin, identity: 2 cm (cost 2) is nearer than 30 deg (cost 3)
    assert deg[2] == pytest.approx(30, abs=1e-4) and cm[2] == pytest.approx(0)


class _ReplayPositives:
    """A stand-in planner that 'samples' the object's own strict positives, in the view's O."""

    def __init__(self, dataset, name):
        o = dataset.object_grasps(name)
        self.pos_M, self.dataset, self.name = o.grasps_M[o.labels].astype(np.float64), dataset, name

    def plan(self, p_OP, num_grasps, method, seed):
        _, X_MO = self.dataset.cloud(self.name, seed)
        g = transform_grasps(rigid_inverse(X_MO), self.pos_M[np.arange(num_grasps) % len(self.pos_M)])
        return type("R", (), {"grasps_O": g})()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_generator_that_replays_its_positives_matches_them():
    from dexgrasp_system.data.loader import GraspDataset

    ds = GraspDataset(None, ("train",), "strict", sources=fidelity.SOURCES)
    name = "train_sphere_0001"
    o = ds.object_grasps(name)
    n = int(o.labels.sum())
    rows = fidelity.object_fidelity(ds, name, {"replay": _ReplayPositives(ds, name)}, ("replay",), 1, n)
    (r,) = rows
    assert r["num_grasps"] == n == r["positives"]
    assert r["strict_success_rate"] == pytest.approx(r["positives_strict_success_rate"])
    assert r["median_penetration_cm"] == pytest.approx(r["positives_median_penetration_cm"], abs=1e-6)
    assert r["nearest_positive_cm"] == pytest.approx(0, abs=1e-6)
    assert r["radial_offset_cm"] == pytest.approx(0, abs=1e-6)
    assert r["distinct_positives"] == int((o.source[o.labels] == 0).sum())
    (s,) = fidelity.summary_rows(rows, ("replay",))
    assert s["success_ratio"] == pytest.approx(1.0)


def test_bad_requests_fail_before_work():
    with pytest.raises(ValueError, match="does not apply"):
        fidelity.run(mesh_dir="x")
    with pytest.raises(ValueError, match="unknown method|method"):
        fidelity.run(methods=("no-such-method",))
