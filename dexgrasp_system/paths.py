"""Where the project's files live. Every other module asks here instead of building paths."""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent
MODELS_DIR = REPO_DIR / "models" / "franka_allegro"
CONTROLLERS_DIR = REPO_DIR / "controllers"
STATIONS_DIR = REPO_DIR / "stations"
PROTOCOLS_DIR = PACKAGE_DIR / "sim" / "protocols"  # the grasp-trial protocols, one YAML each ...
PROTOCOL_NAMES = ("dexdiffuser", "strict")  # ... named so (sim/protocol.py loads them)

PANDA_URDF = MODELS_DIR / "panda_arm.urdf"
ALLEGRO_URDF = MODELS_DIR / "allegro_hand_right.urdf"
MOUNT_URDF = MODELS_DIR / "allegro_mount.urdf"
TABLE_SDF = MODELS_DIR / "table.sdf"
ROBOT_DIRECTIVES = MODELS_DIR / "panda_allegro.dmd.yaml"
MODELS_PACKAGE_XML = MODELS_DIR / "package.xml"
DEFAULT_GAINS = CONTROLLERS_DIR / "sim_gains.yaml"
DEFAULT_STATION = STATIONS_DIR / "sim.yaml"


def require_file(path: Path, what: str) -> Path:
    """Returns ``path`` if it is a file, else raises FileNotFoundError naming ``what``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found at '{path}'. Is this a complete checkout of dexgrasp_system?")
    return path


def repo_relative(path) -> str:
    """``path`` relative to the repository when it lies inside it (as recorded in provenance, so that
    a clone elsewhere reads the same), else absolute; '' for an empty path."""
    if not str(path):
        return ""
    p = Path(path).resolve()
    try:
        return p.relative_to(REPO_DIR).as_posix()
    except ValueError:
        return str(p)

