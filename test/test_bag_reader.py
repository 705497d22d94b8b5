"""Tests of impedance_learning/bag/reader.py's BagStream: a bag read as it is played, from any time on."""

import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from impedance_learning.bag.reader import BagReadError, BagStream, read_bag
from impedance_learning.bag import writer
from impedance_learning.bag.writer import BagWriter, qos_dict

N = 3000


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch):
    """Chunks of 1 kB: a bag of many chunks to seek among."""
    monkeypatch.setattr(writer, "CHUNK_SIZE", 1024)


def two_topic_bag(directory):
    """/a at 1 kHz for 3 s, /b every 10 ms."""
    with BagWriter(directory) as w:
        w.add_topic("/a", "std_msgs/msg/String", [qos_dict("reliable", "volatile", 10)])
        w.add_topic("/b", "std_msgs/msg/String", [qos_dict("reliable", "transient_local", 1)])
        for k in range(N):
            w.write("/a", serialize_message(String(data=f"a{k}")), k * 1_000_000)
            if k % 10 == 5:
                w.write("/b", serialize_message(String(data=f"b{k}")), k * 1_000_000)
    return directory


def test_the_summary_gives_what_reading_the_whole_bag_gives(tmp_path):
    """info, count and time range equal read_bag's topics, number of messages, first and last log time."""
    bag = two_topic_bag(tmp_path / "bag")
    info, messages = read_bag(bag)
    stream = BagStream(bag)
    try:
        assert len(stream._reader.get_summary().chunk_indexes) > 10
        assert stream.info == info and stream.count == len(messages) == N + N // 10
        assert stream.range == (messages[0][0], messages[-1][0])
    finally:
        stream.close()


@pytest.mark.parametrize("start_ns", [0, 1_234_500_000, 1_234_567_891, 2_999_000_000])
def test_messages_from_a_time_are_the_whole_bag_s_from_the_first_at_or_after_it(tmp_path, start_ns):
    """messages(t): exactly read_bag's messages with a log time >= t, in log-time order."""
    bag = two_topic_bag(tmp_path / "bag")
    _, messages = read_bag(bag)
    stream = BagStream(bag)
    try:
        got = list(stream.messages(start_ns))
    finally:
        stream.close()
    want = [m for m in messages if m[0] >= start_ns]
    assert got == want and got


def test_an_unfinished_recording_is_refused_naming_it(tmp_path):
    """A file cut before its summary: BagReadError naming the file."""
    bag = two_topic_bag(tmp_path / "bag")
    mcap = next(bag.glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagReadError, match="cut.mcap"):
        BagStream(cut)
