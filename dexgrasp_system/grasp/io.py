"""Save and load grasp batches as .npz files, without pickle, written atomically.

A file holds ``grasps`` (B, 25) float32 or float64, ``frame`` (the reference frame's monogram
letter, e.g. "O" or "M") and a JSON ``metadata`` dict. A failed save never damages an existing file.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from dexgrasp_system.atomic import atomic_write_bytes
from dexgrasp_system.grasp.representation import check_grasps

FORMAT_VERSION = 1


def save_grasps(path: str | Path, grasps, frame: str, metadata: dict | None = None) -> Path:
    """Validates, then writes atomically (a temporary file in the same folder, then a rename)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"grasp files end in .npz, got '{path.name}'")
    if not (isinstance(frame, str) and frame.isalpha() and frame.isupper() and len(frame) <= 3):
        raise ValueError(f"frame must be a monogram letter such as 'O' or 'M', got {frame!r}")
    g = np.asarray(check_grasps(np.asarray(grasps)).numpy())
    if g.dtype not in (np.float32, np.float64):
        g = g.astype(np.float64)
    meta = json.dumps({"format_version": FORMAT_VERSION, **(metadata or {})})
    buffer = io.BytesIO()
    np.savez(buffer, grasps=g, frame=np.array(frame), metadata=np.array(meta))
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_grasps(path: str | Path) -> tuple[np.ndarray, str, dict]:
    """Returns (grasps (B, 25), frame, metadata). Raises FileNotFoundError or ValueError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"grasp file not found: '{path}'")
    try:
        with np.load(path, allow_pickle=False) as z:
            g, frame, meta = z["grasps"], str(z["frame"]), json.loads(str(z["metadata"]))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as e:
        raise ValueError(f"'{path}' is not a readable grasp file (corrupt or truncated?): {e}") from e
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"'{path}' has format version {meta.get('format_version')}, expected {FORMAT_VERSION}")
    check_grasps(g, name=f"grasps in '{path}'")
    return g, frame, meta
