"""Tests of impedance_cell recover: an unfinished bag (writer killed) becomes a finished one."""


import pytest

import support
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from impedance_learning.bag.writer import BagWriter, qos_dict
from impedance_learning.bag.recover import recover

FLUSHED = 300  # messages written out with flush() before the "kill"


def killed_bag(tmp_path, cut: int = 0):
    """A bag whose writer wrote FLUSHED messages in 3 flushed chunks, then 50 more unflushed, and was
    never closed; the file's bytes as a kill -9 would leave them, minus ``cut`` bytes at the end."""
    live = tmp_path / "live"
    w = BagWriter(live)
    w.add_topic("/chatter", "std_msgs/msg/String", [qos_dict("reliable", "volatile", 1000)])
    for k in range(FLUSHED + 50):
        w.write("/chatter", serialize_message(String(data=f"m{k}")), k * 1_000_000)
        if k % 100 == 99 and k < FLUSHED:
            w.flush()
    bag = tmp_path / "bag"
    bag.mkdir()
    data = (live / "live_0.mcap").read_bytes()
    (bag / "bag_0.mcap").write_bytes(data[: len(data) - cut] if cut else data)
    return bag


def read_all(directory):
    return [m.data for _, _, m in support.bag_log(directory)]


def test_an_unfinished_bag_is_unreadable_then_recovered_whole(tmp_path):
    """rosbags refuses the unfinished bag (the directory: no metadata.yaml; its .mcap file: no end magic);
    after recover it reads every flushed message, in order."""
    from rosbags.highlevel import AnyReaderError

    bag = killed_bag(tmp_path)
    with pytest.raises(FileNotFoundError, match="metadata"):
        read_all(bag)
    with pytest.raises(AnyReaderError, match="end magic"):
        read_all(bag / "bag_0.mcap")
    result = recover(bag)
    got = read_all(bag)
    assert got == [f"m{k}" for k in range(FLUSHED)] and result["messages"] == FLUSHED
    assert (bag / "bag_0.mcap.unfinished").is_file()


@pytest.mark.parametrize("cut", [1, 37, 500])
def test_a_cut_off_chunk_is_dropped_and_no_complete_one_is_lost(tmp_path, cut):
    """A file cut inside its last chunk: the complete chunks (200 messages at least) are all kept."""
    bag = killed_bag(tmp_path, cut)
    recover(bag)
    got = read_all(bag)
    assert len(got) >= 200 and got == [f"m{k}" for k in range(len(got))]


def recover_cli(path):
    return support.cli("recover", path)


def test_the_cli_recovers_and_refuses_what_it_cannot(tmp_path):
    """Exit 0 on an unfinished bag; exit 2 and one line for a finished bag, a non-MCAP file and a
    missing directory, and nothing is changed."""
    bag = killed_bag(tmp_path)
    proc = recover_cli(bag)
    assert proc.returncode == 0 and "recovered 300 messages" in proc.stderr, proc.stderr
    proc = recover_cli(bag)  # finished now
    assert proc.returncode == 2 and "already a finished bag" in proc.stderr
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not mcap" * 10)
    proc = recover_cli(junk)
    assert proc.returncode == 2 and "not an MCAP file" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in junk.iterdir()) == ["junk_0.mcap"]
    proc = recover_cli(tmp_path / "nothing")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
