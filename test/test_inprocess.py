"""Tests of impedance_learning/bag/inprocess.py's recording profiles: what the in-process bag holds."""

from pathlib import Path

import pytest
import yaml

from impedance_learning.bag import inprocess
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros import interfaces


@pytest.mark.parametrize("profile", interfaces.BAG_PROFILES)
def test_every_profile_that_writes_a_bag_holds_every_topic_the_in_process_recorder_writes(profile):
    """TOPICS and the profile's in common are all of TOPICS: none of the samples and weights streams."""
    assert inprocess.topics_for(profile) == inprocess.TOPICS


def test_a_profile_that_leaves_out_a_topic_it_writes_is_refused_naming_it():
    with pytest.raises(ConfigError, match="record: none: the in-process recorder cannot leave out /clock"):
        inprocess.topics_for("none")


def test_the_in_process_bag_names_its_profile_in_its_metadata(smoke_on_the_graph_schedule):
    """metadata.yaml's custom_data: impedance_cell.record_profile: lean (the default)."""
    meta = Path(smoke_on_the_graph_schedule["out_dir"]) / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {interfaces.RECORD_PROFILE_KEY: "lean"}
