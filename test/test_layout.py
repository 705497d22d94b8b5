"""Tests of impedance_learning/cell/layout.py: the shipped Foxglove layout, config/foxglove/cell.json."""

import json
import re

import pytest

from impedance_learning.cell import layout
from impedance_learning.ros import interfaces
from impedance_learning.share import config_dir

PATH = re.compile(r"^(?P<topic>/[A-Za-z0-9_/]+?)(?P<fields>(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?)*)$")


def path_problem(path: str) -> str:
    """Why a Foxglove message path does not name a topic of ros/interfaces.py and fields its type has ("")."""
    m = PATH.match(path)
    if m is None:
        return f"{path}: not a message path"
    topics = {t.name: t.type for t in interfaces.TOPICS}
    topic = m["topic"]
    if topic not in topics:
        return f"{path}: no topic {topic} in ros/interfaces.py"
    cls = interfaces.message_class(topics[topic])
    for part in [p for p in m["fields"].split(".") if p]:
        name, index = (part.split("[") + [None])[:2]
        types = cls.get_fields_and_field_types()
        if name not in types:
            return f"{path}: {cls.__name__} has no field {name}"
        kind = types[name]
        if index is not None:
            if not kind.startswith("sequence<") and "[" not in kind:
                return f"{path}: {cls.__name__}.{name} is not an array"
            kind = kind.removeprefix("sequence<").rstrip(">").split("[")[0]
        if "/" in kind:
            cls = interfaces.message_class(kind.replace("/", "/msg/", 1))
    return ""


def test_the_shipped_layout_is_what_the_code_generates():
    assert (config_dir() / layout.LAYOUT_FILE).read_text() == layout.layout_json()


def test_every_message_path_of_the_layout_names_a_topic_and_fields_that_exist():
    paths = layout.message_paths()
    assert len(paths) >= 9
    assert [p for p in paths if path_problem(p)] == []
    text = json.dumps(json.loads(layout.layout_json()))
    assert all(p in text for p in paths)  # (the file names what message_paths says)


@pytest.mark.parametrize("path", ["/ft_sensor/wrench.wrench.force.w", "/no/such/topic.data",
                                  "/controller/phase.data[3]", "/ee_pose.pose.orientation.v"])
def test_the_path_check_refuses_what_does_not_exist(path):
    assert path_problem(path)


def test_the_layout_has_the_3d_view_the_plots_and_the_trials_table():
    panels = re.findall(r'"panelType": "(\w+)"', layout.layout_json())
    assert sorted(panels) == sorted(["ThreeDee", "Table"] + ["Plot"] * len(layout.PLOTS))
