"""What every benchmark shares: the JSON/markdown report and the machine description.

Every report has the form {"suite", "command", "git_commit", "machine", "rows": [...]} with flat
rows. Reports go to ``bench_results/<suite>.json`` and ``.md`` unless ``--json`` names a file.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from dexgrasp_system import paths
from dexgrasp_system.atomic import atomic_write_text

RESULTS_DIR = paths.REPO_DIR / "bench_results"
# The grasp-trial protocols the grasp benches judge by (paths.PROTOCOL_NAMES, in report order): `strict` first, the
# quality judge (its penetration is the one reported), then `dexdiffuser`, the paper's lenient one, beside it.
PROTOCOLS = ("strict", "dexdiffuser")


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=paths.REPO_DIR, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=paths.REPO_DIR,
                               capture_output=True, text=True).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def command_line() -> str:
    return "python -m dexgrasp_system.bench " + " ".join(sys.argv[1:]) if sys.argv else ""


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    if not rows:
        return "(no rows)\n"
    if columns is None:  # the union of the rows' keys, in first-seen order
        columns = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


_atomic_write = atomic_write_text


def write_report(suite: str, rows: list[dict], json_path: str | Path | None = None, notes: str = "",
                 columns: list[str] | None = None, inputs: dict | None = None) -> dict:
    """Writes the JSON report and a markdown twin next to it; returns the report. ``inputs`` (optional) says what
    the suite ran on (objects, views, weights' hashes, ...), so that separate runs can be shown to match."""
    report = {"suite": suite, "command": command_line(), "git_commit": git_commit(), "machine": machine(),
              **({"inputs": inputs} if inputs is not None else {}), "rows": rows}
    jp = Path(json_path) if json_path else RESULTS_DIR / f"{suite}.json"
    _atomic_write(jp, json.dumps(report, indent=1) + "\n")
    md = [f"### bench {suite}", "", f"`{report['command']}` at `{report['git_commit']}` on "
          f"{report['machine']['cpu']} ({report['machine']['cores']} cores)", "", markdown_table(rows, columns)]
    if notes:
        md += [notes, ""]
    _atomic_write(jp.with_suffix(".md"), "\n".join(md))
    return report
