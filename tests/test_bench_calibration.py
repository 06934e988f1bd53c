"""AUROC, ECE and the reliability bins against independent references (scikit-learn's definitions,
written out by hand here) and closed-form cases."""

import numpy as np
import pytest

from dexgrasp_system.bench import calibration as cal


def _auroc_by_pairs(p, y):
    pos, neg = p[y], p[~y]
    return float(np.mean([(a > b) + 0.5 * (a == b) for a in pos for b in neg]))


def test_auroc_matches_the_pairwise_definition_with_ties():
    rng = np.random.default_rng(0)
    p = np.round(rng.random(200), 1)  # many ties
    y = rng.random(200) < p
    assert cal.auroc(p, y) == pytest.approx(_auroc_by_pairs(p, y.astype(bool)), abs=1e-12)
    assert cal.auroc([0.1, 0.9], [0, 1]) == 1.0 and cal.auroc([0.9, 0.1], [0, 1]) == 0.0
    assert cal.auroc([0.3, 0.3], [0, 1]) == 0.5 and cal.auroc([0.2, 0.4], [1, 1]) is None


def test_ece_is_zero_when_calibrated_and_the_gap_when_not():
    # every grasp predicted 0.8, 80 % of them succeed: calibrated
    p, y = np.full(100, 0.8), np.arange(100) < 80
    assert cal.ece(p, y) == pytest.approx(0.0, abs=1e-12)
    # predicted 0.99 but only half succeed: ECE = 0.49
    assert cal.ece(np.full(10, 0.99), np.arange(10) < 5) == pytest.approx(0.49)
    # two bins of equal weight: predicted 0.15 with 10 % successes, 0.75 with 60 %: gaps 0.05 and 0.15
    p = np.r_[np.full(50, 0.15), np.full(50, 0.75)]
    y = np.r_[np.arange(50) < 5, np.arange(50) < 30]
    assert cal.ece(p, y) == pytest.approx(0.5 * 0.05 + 0.5 * 0.15)


def test_metrics_and_majority_rate():
    p = np.array([0.9, 0.8, 0.2, 0.1, 0.7])
    y = np.array([1, 0, 0, 0, 1], bool)
    m = cal.classifier_metrics(p, y)
    assert m["recall_pos"] == 1.0 and m["recall_neg"] == pytest.approx(2 / 3)
    assert m["accuracy"] == pytest.approx(0.8) and m["balanced_accuracy"] == pytest.approx(5 / 6)
    assert m["majority_rate"] == pytest.approx(0.6)
    bins = cal.reliability(p, y, 5)  # bins (lo, hi], the first [0, 0.2]
    assert [b["count"] for b in bins] == [2, 0, 0, 2, 1]
    assert bins[3]["mean_p"] == pytest.approx(0.75) and bins[3]["frac_pos"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        cal.classifier_metrics([1.2], [1])
    with pytest.raises(ValueError, match="one length"):
        cal.classifier_metrics([0.2, 0.3], [1])
