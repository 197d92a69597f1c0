"""Scenario loading: shipped files load; bad input names the file, field and what is accepted."""

import textwrap

import pytest

from conftest import SCENARIOS
from tamp_rearr.assets.catalog import scenario_objects
from tamp_rearr.config import load_scenario, scenario_from_dict
from tamp_rearr.errors import ScenarioError

TABLE2 = ["table2_3to7", "table2_3to7_swap", "table2_3to7_selective", "table2_3to7_selective_swap",
          "table2_16to20_clutter_selective", "table2_16to20_clutter_selective_swap"]


def write(tmp_path, text, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def error_of(path) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return str(info.value)


def test_every_shipped_scenario_loads_and_fits():
    files = sorted(SCENARIOS.glob("*.yaml"))
    assert {f.stem for f in files} >= {"quickstart", "table3_10objects", "table3_20objects", *TABLE2}
    for f in files:
        scenario = load_scenario(f)
        if scenario.objects.source == "builtin":
            assert len(scenario_objects(scenario)) >= scenario.episode.initial_objects[1]


def test_table2_rows_match_the_paper_settings():
    rows = {name: load_scenario(SCENARIOS / f"{name}.yaml").episode for name in TABLE2}
    assert rows["table2_3to7"].initial_objects == (3, 7) and not rows["table2_3to7"].swap
    assert rows["table2_3to7_swap"].swap and not rows["table2_3to7_swap"].selective
    assert rows["table2_3to7_selective"].goal_objects == (1, 5) and rows["table2_3to7_selective"].selective
    last = rows["table2_16to20_clutter_selective_swap"]
    assert (last.initial_objects, last.goal_objects, last.clutter, last.selective, last.swap) == \
        ((16, 20), (5, 10), True, True, True)
    assert all(r.rotation for r in rows.values())


def test_unknown_key_names_the_field_path_and_the_accepted_keys(tmp_path):
    path = write(tmp_path, """
        episode:
          initial_objects: [3, 5]
          goal_objects: [3, 5]
          swapp: true
        """)
    msg = error_of(path)
    assert str(path) in msg and "'episode.swapp'" in msg and "unknown key" in msg
    assert "swap" in msg.split("accepted keys")[1]


def test_wrong_type_names_field_value_and_expected_type(tmp_path):
    msg = error_of(write(tmp_path, "episode: {rotation: 'yes'}\n"))
    assert "'episode.rotation'" in msg and "'yes'" in msg and "true or false" in msg
    msg = error_of(write(tmp_path, "world: {camera: {fx: fast}}\n"))
    assert "'world.camera.fx'" in msg and "a number" in msg


def test_reversed_range_is_rejected(tmp_path):
    msg = error_of(write(tmp_path, "episode: {initial_objects: [7, 3], goal_objects: [7, 3]}\n"))
    assert "'episode.initial_objects'" in msg and "[7, 3]" in msg and "min <= max" in msg


def test_goal_count_larger_than_initial_is_rejected(tmp_path):
    msg = error_of(write(tmp_path, "episode: {initial_objects: [3, 7], goal_objects: [1, 9], selective: true}\n"))
    assert "'episode.goal_objects'" in msg and "at most 6" in msg
    msg = error_of(write(tmp_path, "episode: {initial_objects: [3, 7], goal_objects: [1, 5]}\n"))
    assert "'episode.goal_objects'" in msg and "selective: true" in msg


def test_literal_choices_are_listed(tmp_path):
    msg = error_of(write(tmp_path, "policy: magic\n"))
    assert "'policy'" in msg and "'oracle'" in msg and "'agent'" in msg


def test_invalid_yaml_and_missing_file(tmp_path):
    msg = error_of(write(tmp_path, "episode: {initial_objects: [3, 5\n"))
    assert "not valid YAML" in msg and "line" in msg
    missing = tmp_path / "nope.yaml"
    assert str(missing) in error_of(missing)


def test_more_objects_than_the_set_holds(tmp_path):
    scenario = load_scenario(write(tmp_path, """
        objects: {split: test}
        episode: {initial_objects: [3, 12], goal_objects: [3, 12]}
        """))
    with pytest.raises(ScenarioError) as info:
        scenario_objects(scenario)
    assert "'episode.initial_objects'" in str(info.value) and "has only" in str(info.value)


def test_more_objects_than_fit_on_the_workspace(tmp_path):
    scenario = load_scenario(write(tmp_path, """
        world: {workspace_x: [0.3, 0.45], workspace_y: [-0.1, 0.1]}
        episode: {initial_objects: [16, 20], goal_objects: [5, 10], selective: true}
        """))
    with pytest.raises(ScenarioError) as info:
        scenario_objects(scenario)
    assert "workspace" in str(info.value) and "'episode.initial_objects'" in str(info.value)


def test_unknown_object_in_include():
    scenario = scenario_from_dict({"objects": {"include": ["apple", "unobtainium"]},
                                   "episode": {"initial_objects": [1, 1], "goal_objects": [1, 1]}}, "x.yaml")
    with pytest.raises(ScenarioError) as info:
        scenario_objects(scenario)
    assert "'objects.include'" in str(info.value) and "'unobtainium'" in str(info.value)


def test_folder_source_needs_a_folder():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"objects": {"source": "folder"}}, "x.yaml")
    assert "'objects.folder'" in str(info.value)


def test_swap_takes_true_false_or_any_and_nothing_that_only_compares_equal(tmp_path):
    ok = write(tmp_path, "episode: {initial_objects: [3, 5], goal_objects: [3, 5], swap: any}\n", "ok.yaml")
    assert load_scenario(ok).episode.swap == "any"
    msg = error_of(write(tmp_path, "episode: {swap: 1}\n"))
    assert "'episode.swap'" in msg and "'any'" in msg
