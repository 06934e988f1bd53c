"""The system packages the project's wheels need are present, and setup/install_prereqs reports what is not.

The first test is the check a bare machine fails: ``ldd`` (an independent reference: the dynamic
loader's own resolution) on every native module of the wheels the project loads. The others run
the prerequisites step itself against stand-in ``dpkg-query``/``apt-get``/``id``/``sudo`` commands,
so its install-or-explain behaviour is checked without touching the machine's packages.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PREREQS = ROOT / "setup" / "install_prereqs"

# Wheels with native modules that the project imports. open3d's ML plug-ins are left out: they are
# loaded only by open3d.ml with TensorFlow or a CUDA build of torch (their unresolved libraries are
# libtensorflow_framework and libcudart), and the project never imports open3d.ml.
NATIVE_PACKAGES = ("open3d", "pydrake", "torch", "coacd")
OPTIONAL_PLUGINS = {"open3d_tf_ops.so", "open3d_torch_ops.so"}


def _package_dirs(name: str) -> list[Path]:
    """The package's folder and its auditwheel ``<name>.libs`` sibling, found without importing it."""
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations, f"{name} is not installed: run `make test`"
    dirs = [Path(p) for p in spec.submodule_search_locations]
    return dirs + [d.parent / f"{name}.libs" for d in dirs if (d.parent / f"{name}.libs").is_dir()]


def _native_modules(name: str) -> list[Path]:
    files = [f for d in _package_dirs(name) for f in d.rglob("*.so*") if f.is_file()]
    return sorted(f for f in files if f.name not in OPTIONAL_PLUGINS)


def _unresolved(path: Path) -> list[str]:
    out = subprocess.run(["ldd", str(path)], capture_output=True, text=True).stdout
    return [line.split("=>")[0].strip() for line in out.splitlines() if "not found" in line]


@pytest.mark.skipif(shutil.which("ldd") is None, reason="no ldd on this system (not glibc Linux)")
@pytest.mark.parametrize("package", NATIVE_PACKAGES)
def test_native_modules_resolve_every_shared_library(package):
    modules = _native_modules(package)
    assert modules, f"{package} has no native modules: the scan looked in the wrong place"
    missing = {}
    for module in modules:
        for lib in _unresolved(module):
            missing.setdefault(lib, []).append(module.name)
    assert not missing, (
        f"{package}: unresolved shared libraries "
        + "; ".join(f"{lib} (needed by {', '.join(sorted(set(m)))})" for lib, m in sorted(missing.items()))
        + ". Run setup/install_prereqs (as root or with sudo), which installs the system packages; see README")


def _fake_bin(tmp_path: Path, installed: set[str], uid: int, sudo_ok: bool) -> dict:
    """A PATH whose dpkg-query knows only ``installed``, whose apt-get logs its calls, and a given uid."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "apt.log"
    scripts = {
        "dpkg-query": "pkg=${@: -1}\ncase \" $INSTALLED \" in *\" $pkg \"*) printf 'install ok installed';; "
                      "*) exit 1;; esac",
        "apt-get": f'echo "$*" >> {log}\nif [ "$1" = install ]; then exit 0; fi',
        "id": f"echo {uid}",
        "sudo": '[ "$1" = -n ] && shift; exec "$@"' if sudo_ok else "exit 1",
    }
    for name, body in scripts.items():
        (bin_dir / name).write_text(f"#!/usr/bin/env bash\n{body}\n")
        (bin_dir / name).chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}:/usr/bin:/bin", "INSTALLED": " ".join(sorted(installed)),
           "PYTHON": "true"}
    return env, log


def _run(env, *args):
    return subprocess.run(["bash", str(PREREQS), *args], capture_output=True, text=True, env=env, timeout=60)


def test_prereqs_is_a_no_op_when_everything_is_installed(tmp_path):
    env, log = _fake_bin(tmp_path, {"libusb-1.0-0", "chromium"}, uid=1000, sudo_ok=False)
    proc = _run(env, "--test")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and not log.exists()


def test_prereqs_without_root_stops_with_the_exact_apt_get_command(tmp_path):
    env, log = _fake_bin(tmp_path, set(), uid=1000, sudo_ok=False)
    proc = _run(env, "--test")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "sudo apt-get install -y --no-install-recommends libusb-1.0-0 chromium" in lines[0]
    assert not log.exists(), "nothing may be installed without root"


def test_prereqs_for_run_does_not_ask_for_a_browser(tmp_path):
    env, _ = _fake_bin(tmp_path, set(), uid=1000, sudo_ok=False)
    proc = _run(env)
    assert proc.returncode == 1
    assert "libusb-1.0-0" in proc.stderr and "chromium" not in proc.stderr


@pytest.mark.parametrize("uid, sudo_ok", [(0, False), (1000, True)])
def test_prereqs_as_root_or_with_sudo_updates_once_then_installs_what_is_missing(tmp_path, uid, sudo_ok):
    env, log = _fake_bin(tmp_path, {"libusb-1.0-0"}, uid=uid, sudo_ok=sudo_ok)
    # The stand-in dpkg-query never learns of the install, so the step's own post-install check fails:
    # that is the "apt-get did not install" path, after exactly one update and one install of chromium.
    proc = _run(env, "--test")
    calls = log.read_text().splitlines()
    assert calls[0].startswith("update") and sum(c.startswith("update") for c in calls) == 1
    assert [c for c in calls if c.startswith("install")] == ["install -y -q --no-install-recommends chromium"]
    assert proc.returncode == 1 and "apt-get did not install chromium" in proc.stderr


def test_prereqs_rejects_unknown_options(tmp_path):
    env, _ = _fake_bin(tmp_path, set(), uid=0, sudo_ok=False)
    proc = _run(env, "--yes")
    assert proc.returncode == 2 and "usage" in proc.stderr
