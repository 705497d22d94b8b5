"""Tests of impedance_learning.bag: rosbag2 bags in MCAP, read back by rosbags and by mcap + mcap_ros2."""

import pytest
import yaml
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

import support
from impedance_learning.bag import writer as bag
from impedance_learning.bag.writer import BagError, BagWriter, qos_dict

RELIABLE = [qos_dict("reliable", "volatile", 10)]


def write_small_bag(directory, n=50):
    with BagWriter(directory) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState", RELIABLE)
        w.add_topic("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped", RELIABLE)
        for k in range(n):
            # every array filled, as /joint_states carries them (rosbags refuses rclpy's padding after
            # trailing empty sequences: "CDR message size mismatch")
            js = JointState(name=["j1", "j2"], position=[0.1 * k, -0.1 * k], velocity=[0.0, 0.0], effort=[1.0, 2.0])
            js.header.stamp.nanosec = k * 1_000_000
            w.write("/joint_states", serialize_message(js), k * 1_000_000)
            ws = WrenchStamped()
            ws.wrench.force.x = float(k)
            w.write("/ft_sensor/wrench", serialize_message(ws), k * 1_000_000)
    return directory


def test_definition_lists_every_dependency_once():
    """WrenchStamped's schema: its text, then Header, Time, Wrench, Vector3, each once after the separator."""
    text = bag.message_definition("geometry_msgs/msg/WrenchStamped")
    deps = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert sorted(deps) == ["builtin_interfaces/Time", "geometry_msgs/Vector3", "geometry_msgs/Wrench",
                            "std_msgs/Header"]
    assert text.count(bag.SEPARATOR) == 4


def test_type_hash_is_the_rihs01_string():
    h = bag.type_hash("sensor_msgs/msg/JointState")
    assert h.startswith("RIHS01_") and len(h) == 7 + 64


def test_rosbags_reads_the_directory_and_the_bare_file(tmp_path):
    """rosbags' AnyReader decodes every message, from the bag directory and from the .mcap alone."""
    d = write_small_bag(tmp_path / "small")
    for path in (d, d / "small_0.mcap"):
        got = [(topic, m) for topic, _, m in support.bag_log(path)]
        assert len(got) == 100
        js = [m for topic, m in got if topic == "/joint_states"]
        assert [round(m.position[0], 9) for m in js] == [round(0.1 * k, 9) for k in range(50)]


def test_mcap_ros2_decodes_every_message_and_channels_carry_qos_and_hash(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    d = write_small_bag(tmp_path / "small")
    with open(d / "small_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 100
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == RELIABLE
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        forces = [m.wrench.force.x for _, c, _, m in reader.iter_decoded_messages() if c.topic == "/ft_sensor/wrench"]
    assert forces == [float(k) for k in range(50)]


def test_metadata_yaml_has_every_key_and_counts(tmp_path):
    d = write_small_bag(tmp_path / "small")
    info = yaml.safe_load((d / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert set(info) == {"version", "storage_identifier", "duration", "starting_time", "message_count",
                         "topics_with_message_count", "compression_format", "compression_mode",
                         "relative_file_paths", "files", "custom_data", "ros_distro"}
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 100
    assert info["duration"] == {"nanoseconds": 49_000_000}
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {"/joint_states": 50, "/ft_sensor/wrench": 50}
    assert info["files"][0]["message_count"] == 100


def test_custom_data_goes_into_metadata_yaml(tmp_path):
    """BagWriter's custom_data is metadata.yaml's (rosbag2 version 9: strings), empty unless given."""
    with BagWriter(tmp_path / "tagged", custom_data={"impedance_cell.record_profile": "lean"}):
        pass
    with BagWriter(tmp_path / "plain"):
        pass
    custom = {name: yaml.safe_load((tmp_path / name / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
              ["custom_data"] for name in ("tagged", "plain")}
    assert custom == {"tagged": {"impedance_cell.record_profile": "lean"}, "plain": {}}


def test_a_directory_with_a_bag_is_refused_and_other_files_are_not(tmp_path):
    """A second bag never overwrites one; run.json or logs/ beside the bag are fine."""
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "run.json").write_text("{}")
    write_small_bag(tmp_path / "x", n=1)
    with pytest.raises(BagError, match="already holds a bag"):
        BagWriter(tmp_path / "x")


def test_an_unknown_type_is_refused(tmp_path):
    with BagWriter(tmp_path / "b") as w, pytest.raises(BagError, match="no msg/Nope.msg"):
        w.add_topic("/x", "std_msgs/msg/Nope", RELIABLE)


def write_chunked(directory, fast: bool):
    """Three topics, log times out of order at the start, 2.5 MB of incompressible messages: four chunks."""
    import random

    rng = random.Random(0)
    with BagWriter(directory, fast_messages=fast) as w:
        w.add_topic("/a", "std_msgs/msg/String", RELIABLE)
        w.add_topic("/b", "std_msgs/msg/String", RELIABLE)
        w.add_topic("/c", "std_msgs/msg/String", RELIABLE)
        for k in range(2600):
            data = rng.randbytes(200 + k % 1400)
            w.write(("/a", "/b", "/c")[k % 3], data, (k if k > 5 else 10 - k) * 1_000_000, publish_time_ns=k)
    return (directory / f"{directory.name}_0.mcap").read_bytes()


def test_the_fast_message_path_writes_the_file_mcaps_writer_writes(tmp_path):
    """BagWriter's own message path (bag._MessagePath, its message indexes packed by _PackedMessageIndex)
    gives the same .mcap, byte for byte, as every message through mcap's Writer.add_message: records,
    chunks, message indexes, statistics, summary."""
    from mcap.reader import make_reader

    fast, plain = write_chunked(tmp_path / "fast", True), write_chunked(tmp_path / "plain", False)
    with open(tmp_path / "fast" / "fast_0.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.chunk_count >= 3 and stats.message_count == 2600
    assert fast == plain


def test_the_fast_message_path_is_the_one_in_use():
    """With the pinned mcap the fast path is found (message_path did not fall back to Writer.add_message)."""
    import io

    from mcap.writer import Writer

    w = Writer(io.BytesIO(), chunk_size=bag.CHUNK_SIZE)
    assert bag.message_path(w, bag.CHUNK_SIZE).__class__ is bag._MessagePath
