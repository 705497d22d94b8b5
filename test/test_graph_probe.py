"""graph_probe.Probe, the integration tests' probe: a callback's exception reaches the test."""

import pytest
from std_msgs.msg import String

from graph_probe import CallbackError, Probe


def test_what_a_callback_raises_is_raised_by_the_next_wait():
    """A subscription callback that raises: wait_for raises CallbackError (the original as its cause)
    instead of the predicate timing out as if nothing had arrived; close raises it too."""
    probe = Probe("probe_errors")
    got = []

    def broken(msg):
        got.append(msg)
        raise ValueError("a broken callback")

    probe.node.create_subscription(String, "probe_errors/topic", broken, 10)
    pub = probe.node.create_publisher(String, "probe_errors/topic", 10)
    try:
        assert probe.wait_for(lambda: pub.get_subscription_count() == 1, timeout=10)
        pub.publish(String(data="x"))
        with pytest.raises(CallbackError, match="a broken callback") as info:
            probe.wait_for(lambda: False, timeout=10)
        assert isinstance(info.value.__cause__, ValueError) and got
    finally:
        with pytest.raises(CallbackError):
            probe.close()
