"""Convex collision pieces: CoACD decomposition for meshes without given pieces, cached outside git.

Why pieces matter: Drake point contact treats a Mesh geometry as its convex hull, so a mug given
as one mesh would collide like a solid cylinder. Objects therefore collide through convex pieces.

Cache: ``${DEXGRASP_CACHE:-~/.cache/dexgrasp_system}/coacd/<sha256>.npz``, keyed by the mesh's
vertices and faces, the CoACD parameters and the CoACD version. Files are written atomically.
Measured on the 2-core reference machine: 0.1 s for a nearly convex blob, 1 to 5 s for the most
complex blobs (complexity 5-6, 2562 vertices) with COACD_PARAMS.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

log = logging.getLogger(__name__)

# Chosen by measurement on blobs: threshold 0.05 and no hull cap took 6 to 7 s per complex blob;
# these settings take at most about 5 s with at most 8 pieces, and every surface point stays
# inside a piece. preprocess "auto" remeshes only non-manifold input (ours is manifold).
COACD_PARAMS: dict = {
    "threshold": 0.1,  # concavity tolerance, relative to the bounding-box diagonal
    "max_convex_hull": 8,  # merge pieces down to at most this many
    "preprocess_mode": "auto",
    "preprocess_resolution": 30,
    "resolution": 500,  # samples for the concavity metric
    "mcts_iterations": 30,
    "mcts_nodes": 8,
    "mcts_max_depth": 2,
    "seed": 0,  # CoACD's own random seed: fixed, so pieces are reproducible
}


def cache_dir() -> Path:
    """The CoACD cache folder, ``${DEXGRASP_CACHE:-~/.cache/dexgrasp_system}/coacd`` (not created here)."""
    root = os.environ.get("DEXGRASP_CACHE") or Path.home() / ".cache" / "dexgrasp_system"
    return Path(root).expanduser() / "coacd"


def _coacd_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coacd")
    except PackageNotFoundError:
        return "missing"


def cache_key(mesh: trimesh.Trimesh, params: dict) -> str:
    """sha256 of the mesh's vertices (float64) and faces (int64), the parameters and the CoACD version."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps(params, sort_keys=True).encode())
    h.update(_coacd_version().encode())
    return h.hexdigest()


def _save_pieces(path: Path, pieces: list[np.ndarray]) -> None:
    """Writes pieces as one (N, 3) vertex array plus per-piece counts, atomically (temp file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:16]}.", suffix=".npz.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, vertices=np.concatenate(pieces), counts=np.array([len(p) for p in pieces]))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _load_pieces(path: Path) -> list[np.ndarray] | None:
    """The cached pieces, or None if the file is missing or unreadable (it is then recomputed)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            vertices, counts = z["vertices"], z["counts"]
        return [np.asarray(p, dtype=float) for p in np.split(vertices, np.cumsum(counts)[:-1])]
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as e:
        log.warning("ignoring unreadable CoACD cache file %s (%s); recomputing", path, e)
        return None


def _run_coacd(mesh: trimesh.Trimesh, params: dict) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, int)), **params)
    return [np.asarray(vertices, dtype=float) for vertices, _ in parts if len(vertices) >= 4]


def decompose(mesh: trimesh.Trimesh, params: dict | None = None, use_cache: bool = True) -> list[np.ndarray]:
    """Convex pieces (vertices (n_i, 3), in the mesh's frame) of a watertight mesh, via CoACD.

    Results are cached (see module docstring). If CoACD is missing or fails, logs a warning and
    returns the mesh's convex hull as a single piece (not cached, so a later call retries).
    """
    params = dict(COACD_PARAMS if params is None else params)
    path = cache_dir() / f"{cache_key(mesh, params)}.npz"
    if use_cache and (cached := _load_pieces(path)) is not None:
        return cached
    try:
        pieces = _run_coacd(mesh, params)
        if not pieces:
            raise RuntimeError("CoACD returned no pieces")
    except Exception as e:  # any CoACD failure falls back to the hull, loudly
        log.warning("CoACD failed on a mesh with %d faces (%s); using its convex hull as the only piece, "
                    "so concave regions will collide as filled", len(mesh.faces), e)
        return [np.asarray(mesh.convex_hull.vertices, dtype=float)]
    if use_cache:
        try:
            _save_pieces(path, pieces)
        except OSError as e:
            log.warning("could not write the CoACD cache file %s (%s); set DEXGRASP_CACHE to a writable folder",
                        path, e)
    return pieces


def convex_pieces(mesh: trimesh.Trimesh, given: list[np.ndarray] | None) -> list[np.ndarray]:
    """The given pieces if any, else a CoACD decomposition of the mesh."""
    return [np.asarray(p, dtype=float) for p in given] if given is not None else decompose(mesh)


def points_in_pieces(pieces_M: list[np.ndarray], p_MQ: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Whether each point p_MQ (N, 3) lies inside (or within tol metres outside the faces of) any piece.

    Uses each hull's face planes; tol > 0 grows every piece by tol along its face normals.
    """
    p_MQ = np.asarray(p_MQ, dtype=float).reshape(-1, 3)
    inside = np.zeros(len(p_MQ), dtype=bool)
    for piece in pieces_M:
        eq = ConvexHull(piece).equations  # rows (n, d): n . p + d <= 0 inside, n unit and outward
        inside |= np.all(p_MQ @ eq[:, :3].T + eq[:, 3] <= tol, axis=1)
    return inside
