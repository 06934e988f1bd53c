"""Classifier quality beyond accuracy: ranking (AUROC), calibration (ECE, the reliability diagram) and
the baselines a success classifier must beat (the majority-class rate, balanced accuracy).

Everything takes probabilities p (N,) in [0, 1] and labels y (N,) in {0, 1}.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexgrasp_system.figures import pyplot, save_figure

NUM_BINS = 10  # equal-width probability bins of the ECE and the reliability diagram


def _check(p, y) -> tuple[np.ndarray, np.ndarray]:
    p, y = np.asarray(p, float).ravel(), np.asarray(y).ravel().astype(bool)
    if p.shape != y.shape or p.size == 0:
        raise ValueError(f"probabilities and labels must be non-empty and of one length, got {p.shape}, {y.shape}")
    if not (np.isfinite(p).all() and ((p >= 0) & (p <= 1)).all()):
        raise ValueError("probabilities must be finite and in [0, 1]")
    return p, y


def auroc(p, y) -> float | None:
    """Area under the ROC curve: the chance a random positive scores above a random negative (ties
    count half), by the rank-sum formula. None when one class is absent."""
    p, y = _check(p, y)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(p, kind="mergesort")
    ranks = np.empty(len(p))
    sorted_p = p[order]
    i = 0
    while i < len(p):  # average ranks over ties
        j = i
        while j + 1 < len(p) and sorted_p[j + 1] == sorted_p[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def reliability(p, y, num_bins: int = NUM_BINS) -> list[dict]:
    """Per equal-width bin: {lo, hi, count, mean_p, frac_pos} (empty bins have count 0 and NaNs)."""
    p, y = _check(p, y)
    edges = np.linspace(0, 1, num_bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1], right=True), 0, num_bins - 1)
    out = []
    for b in range(num_bins):
        m = idx == b
        out.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "count": int(m.sum()),
                    "mean_p": float(p[m].mean()) if m.any() else float("nan"),
                    "frac_pos": float(y[m].mean()) if m.any() else float("nan")})
    return out


def ece(p, y, num_bins: int = NUM_BINS) -> float:
    """Expected calibration error: sum over bins of (bin share) * |mean predicted - observed rate|."""
    bins = reliability(p, y, num_bins)
    n = sum(b["count"] for b in bins)
    return float(sum(b["count"] / n * abs(b["mean_p"] - b["frac_pos"]) for b in bins if b["count"]))


def classifier_metrics(p, y, threshold: float = 0.5) -> dict:
    """Rates in [0, 1]: recall_pos, recall_neg, accuracy, balanced_accuracy, auroc, ece, majority_rate."""
    p, y = _check(p, y)
    pred = p > threshold
    rp = float(pred[y].mean()) if y.any() else None
    rn = float((~pred[~y]).mean()) if (~y).any() else None
    return {"recall_pos": rp, "recall_neg": rn, "accuracy": float((pred == y).mean()),
            "balanced_accuracy": (rp + rn) / 2 if rp is not None and rn is not None else None,
            "auroc": auroc(p, y), "ece": ece(p, y), "majority_rate": float(max(y.mean(), 1 - y.mean()))}


def plot_reliability(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path,
                     title: str = "bench evaluator: reliability on held-out test objects") -> Path:
    """Reliability diagram: observed success rate against mean predicted probability per bin, one line
    per classifier ({name: (p, y)}), with the diagonal of perfect calibration and the bins' counts."""
    plt = pyplot()
    fig, (ax, axc) = plt.subplots(2, 1, figsize=(6.4, 7.2), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfectly calibrated")
    for name, (p, y) in curves.items():
        bins = [b for b in reliability(p, y) if b["count"]]
        ax.plot([b["mean_p"] for b in bins], [b["frac_pos"] for b in bins], "-o", ms=4,
                label=f"{name} (ECE {ece(p, y):.3f})")
        axc.plot([(b["lo"] + b["hi"]) / 2 for b in bins], [b["count"] for b in bins], "-o", ms=3)
    ax.set_ylabel("observed success rate")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title)
    axc.set_yscale("log")
    axc.set_xlabel("predicted success probability")
    axc.set_ylabel("grasps per bin")
    axc.grid(alpha=0.3)
    return save_figure(fig, path)
