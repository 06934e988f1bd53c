"""Every scenario value and run_station argument is checked at the door: one line naming the input and
its allowed range, exit 2 for bad arguments, before any work (the hostile-user cases of the robustness
issue)."""

import dataclasses
import re

import pytest

from dexgrasp_system import paths
from dexgrasp_system.run_station import parse_args
from dexgrasp_system.station.scenario import BoxObjectConfig, Scenario, ScenarioError, load_scenario

BASE = paths.DEFAULT_STATION.read_text()


def _with_line(tmp_path, pattern: str, replacement: str):
    text, n = re.subn(pattern, replacement, BASE, count=1, flags=re.M)
    assert n == 1, pattern
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("pattern, line, field, allowed", [
    (r"^time_step:.*$", "time_step: 0", "time_step", r"\(0, 0.01\] seconds"),
    (r"^time_step:.*$", "time_step: -0.001", "time_step", r"\(0, 0.01\]"),
    (r"^time_step:.*$", "time_step: .nan", "time_step", r"\(0, 0.01\]"),
    (r"^time_step:.*$", "time_step: fast", "time_step", "must be a number"),
    (r"^time_step:.*$", "time_step: 0.001\nq_home_panda: [0.0, 0.1]", "q_home_panda", "7 finite joint angles"),
    (r"^  mass:.*$", "  mass: -0.4", "object.mass", r"\[0.001, 20\] kg"),
    (r"^  size:.*$", "  size: [0.06, 0.09]", "object.size", "3 extents"),
    (r"^  size:.*$", "  size: [0.06, 0.09, big]", "object.size", "list of numbers"),
    (r"^sap_near_rigid_threshold:.*$", "sap_near_rigid_threshold: -0.5", "sap_near_rigid_threshold", r"\[0, 1\]"),
    (r"^sap_near_rigid_threshold:.*$", "sap_near_rigid_threshold: .nan", "sap_near_rigid_threshold", r"\[0, 1\]"),
    (r"^contact_protocol:.*$", "contact_protocol: rubbery", "contact_protocol", "dexdiffuser.*strict"),
])
def test_bad_scenario_values_name_file_field_and_range(tmp_path, pattern, line, field, allowed):
    f = _with_line(tmp_path, pattern, line)
    with pytest.raises(ScenarioError, match=rf"{re.escape(str(f))}: {re.escape(field)}=.*{allowed}"):
        load_scenario(f)


def test_the_shipped_scenarios_load_and_share_the_one_home_pose():
    import yaml

    home = yaml.safe_load((paths.STATIONS_DIR / "home_pose.yaml").read_text())
    for name in ("sim.yaml", "sim_noisy.yaml", "hardware.yaml"):
        s = load_scenario(paths.STATIONS_DIR / name)
        assert (s.q_home_panda, s.q_home_allegro) == (home["q_home_panda"], home["q_home_allegro"])
    assert Scenario().q_home_panda == home["q_home_panda"]
    assert Scenario().q_home_panda is not Scenario().q_home_panda  # each scenario owns its list


def test_code_that_runs_in_a_yaml_tag_is_refused(tmp_path):
    f = tmp_path / "evil.yaml"
    marker = tmp_path / "pwned"
    f.write_text(f'object: !!python/object/apply:os.system ["touch {marker}"]\n')
    with pytest.raises(ScenarioError, match="evil.yaml"):
        load_scenario(f)
    assert not marker.exists()


def test_constructor_and_replace_validate_too():
    with pytest.raises(ScenarioError, match="object.mass"):
        BoxObjectConfig(mass=-1.0)
    with pytest.raises(ScenarioError, match="time_step"):
        dataclasses.replace(Scenario(), time_step=0.0)
    with pytest.raises(ScenarioError, match="object.size"):
        Scenario(object=dataclasses.replace(BoxObjectConfig(), size=[0.1, 0.1]))


@pytest.mark.parametrize("argv, message", [
    (["--yaw", "nan"], "--yaw must be a finite angle"),
    (["--yaw", "inf"], "--yaw must be a finite angle"),
    (["--seed", "-1"], r"--seed must be an integer in \[0, 2\*\*32\)"),
    (["--seed", str(2**70)], r"--seed must be an integer in \[0, 2\*\*32\)"),
    (["--out", "/dev/null/x"], "--out '/dev/null/x' is not a writable folder"),
])
def test_bad_arguments_exit_2_with_one_line_before_any_work(capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        parse_args(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.search(message, err), err


def test_a_bad_station_file_is_a_bad_argument(tmp_path, capsys):
    f = _with_line(tmp_path, r"^  mass:.*$", "  mass: -0.4")
    with pytest.raises(SystemExit) as e:
        parse_args(["--station", str(f), "--object", "box"])
    assert e.value.code == 2
    assert "object.mass=-0.4" in capsys.readouterr().err


def test_the_camera_noise_config_is_depth_noise_flat_with_its_defaults():
    from dexgrasp_system.perception.noise import DepthNoise
    from dexgrasp_system.station.scenario import CameraNoiseConfig

    ours = {f.name: f.default for f in dataclasses.fields(CameraNoiseConfig)}
    for f in dataclasses.fields(DepthNoise):
        if f.name != "enabled":
            assert ours[f.name] == f.default, f.name
    assert CameraNoiseConfig().depth_noise_model() == DepthNoise()
    with pytest.raises(ScenarioError, match="edge_dropout_prob"):
        Scenario(camera_noise=CameraNoiseConfig(edge_dropout_prob=2.0))
