"""Parameters: config/params.yaml is the spec table's, every value validates, bad values are named."""
from pathlib import Path

import pytest

from rope_caging.model.errors import ParameterError
from rope_caging.model.params import SPECS, Params, params_yaml

ROOT = Path(__file__).resolve().parents[1]


def test_config_file_is_generated_from_the_specs():
    assert (ROOT / "config" / "params.yaml").read_text() == params_yaml(), \
        "regenerate: python -c 'from rope_caging.model.params import params_yaml; print(params_yaml(), end=\"\")' > config/params.yaml"


def test_config_file_round_trips_every_default():
    p = Params.from_yaml(ROOT / "config" / "params.yaml")
    assert dict(p) == {s.name: s.default for s in SPECS}


@pytest.mark.parametrize("name,value,match", [
    ("num_isovalues", 0, "below its minimum"), ("num_isovalues", 2.5, "integer"),
    ("up", [0, 1], "3 elements"), ("up", "z", "list"), ("mesh_units", "furlong", "one of"),
    ("tau_g", float("nan"), "finite"), ("fill_holes", 1, "true or false"), ("nope", 1, "unknown"),
])
def test_bad_values_are_refused_with_the_name(name, value, match):
    with pytest.raises(ParameterError, match=match):
        Params({name: value})


def test_replace_and_nested():
    p = Params().replace(gripper__finger_length=0.2)
    assert p["gripper.finger_length"] == 0.2
    assert p.nested()["gripper"]["finger_length"] == 0.2


def test_launch_file_and_replay_default_to_the_same_namespace():
    import re

    from rope_caging.model.params import DEFAULT_NAMESPACE
    from rope_caging.service.replay import output_topics

    launch = (ROOT / "launch" / "rope_caging.launch.py").read_text()
    m = re.search(r'DeclareLaunchArgument\("namespace", default_value="([^"]*)"', launch)
    assert m and "/" + m.group(1).strip("/") == DEFAULT_NAMESPACE
    assert output_topics()["plan"] == DEFAULT_NAMESPACE + "/plan"
