"""The interface table's recording profiles (ros/interfaces.py, RECORD_PROFILES): which topics each bag holds."""

from impedance_learning.bag import render, report
from impedance_learning.ros import interfaces

STREAMS = {"/controller/samples", "/controller/env_samples", "/learner/weights", "/env_id/weights"}
CELL = {t.name for t in interfaces.TOPICS}
# what the README's Foxglove view shows: the 3D panel, the Plot panel and the Raw Messages panel
FOXGLOVE_VIEW = {"/cell/markers", "/ft_sensor/wrench", "/controller/impedance", "/controller/trials"}


def test_the_profiles_are_lean_all_and_none_lean_the_default():
    assert list(interfaces.RECORD_PROFILES) == ["lean", "all", "none"]
    assert interfaces.DEFAULT_RECORD_PROFILE == "lean" and interfaces.BAG_PROFILES == ("lean", "all")


def test_lean_holds_every_cell_topic_but_the_samples_and_weights_streams():
    assert set(interfaces.recorded_topics("lean")) == CELL - STREAMS


def test_all_holds_every_cell_topic_and_none_holds_none():
    assert set(interfaces.recorded_topics("all")) == CELL
    assert interfaces.recorded_topics("none") == ()


def test_a_topic_not_of_the_cell_is_in_every_bag():
    """/rosout (the nodes' log lines), /parameter_events and a stranger's topic: recorded by lean and all."""
    for name in ("/rosout", "/parameter_events", "/someone/else"):
        assert [p for p in interfaces.RECORD_PROFILES if interfaces.recorded(p, name)] == ["lean", "all"], name


def test_lean_holds_every_topic_the_bag_tools_and_the_foxglove_view_read():
    """impedance_cell report (needed and optional topics), render (/cell/markers, /ee_pose, the phases) and
    the README's Foxglove view read nothing lean leaves out."""
    read = set(report.NEEDED + report.OPTIONAL) | {render.MARKERS, "/ee_pose", "/controller/phase"} | FOXGLOVE_VIEW
    assert read <= set(interfaces.recorded_topics("lean")), read - set(interfaces.recorded_topics("lean"))
