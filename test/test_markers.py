"""ros/markers.py: /cell/markers from the CDR template decode to the markers built as rosidl objects."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from impedance_learning.ros import markers


def _marker_sim(kind: str):
    """A simulator in environment ``kind``."""
    from impedance_learning.share import config_dir
    from impedance_learning.core.arm_model import ArmModel
    from sim_node.physics import ArmSimulator

    sim = ArmSimulator(ArmModel(config_dir() / "arm.urdf"), np.array([1.2, 0.6, 0.6, 0.6]), 1e-3)
    sim.set_environment(kind)
    return sim


@pytest.mark.parametrize("kind", ["free", "surface", "crank"])
def test_marker_wire_decodes_to_the_simulator_markers(kind):
    """MarkerWire's bytes decode to what serialising simulator_markers(...) decodes to (every field equal)
    for the first message of a layout and for later ones with other states, stamps and references, with
    and without X_d / X_v."""
    sim = _marker_sim(kind)
    marker_wire = markers.MarkerWire()
    rng = np.random.default_rng(3)
    for i in range(6):
        sim.q = np.array([1.2, 0.6, 0.6, 0.6]) + 0.3 * rng.standard_normal(4)
        X_d = None if i == 3 else rng.uniform(-0.3, 0.3, 2)
        X_v = None if i in (3, 4) else rng.uniform(-0.3, 0.3, 2)
        ns = int(rng.integers(0, 10**12))
        got = deserialize_message(marker_wire.simulator(ns, sim, X_d, X_v), MarkerArray)
        assert got == deserialize_message(serialize_message(markers.simulator_markers(ns, sim, X_d, X_v)), MarkerArray)


def test_marker_wire_uses_its_template_after_the_first_message():
    """After a layout's first message the template is kept (not the serialising fallback), one per layout."""
    sim = _marker_sim("crank")
    marker_wire = markers.MarkerWire()
    for ns in (1, 2, 3):
        marker_wire.simulator(ns, sim, np.zeros(2), None)
    assert len(marker_wire._layouts) == 1 and all(v is not None for v in marker_wire._layouts.values())
    marker_wire.simulator(4, sim, np.zeros(2), np.zeros(2))
    assert len(marker_wire._layouts) == 2 and all(v is not None for v in marker_wire._layouts.values())
