"""The QoS profiles of the cell's topics, chosen per topic (interfaces.py says which topic has which)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# What ``create_publisher(type, topic, 10)`` offers: reliable, volatile, keep last 10.
DEFAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

# Every step's state and command: reliable so lockstep never loses a step; a short queue is enough
# because each state is answered before the next one exists.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# The publishers of those topics keep a deeper history, so a reader that falls behind for a while (the
# recorder, on the learners' CPU) still gets every message: reliable KEEP_LAST drops what the writer no
# longer holds. The controller and the simulator subscribe with STATE_QOS (they want the latest state).
STATE_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
# The newest message only: the simulator takes the controller's references when a marker is due (10 Hz).
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# /clock as ros2 bag play and simulators publish it (rclpy's TimeSource subscribes best effort, depth 1).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
# Samples and weights: reliable with a deep queue, so a busy learner falls behind instead of losing data;
# transient local, so a reader the writer matches late (discovery is per pair of endpoints: the orchestrator
# seeing the learner's subscription does not mean the controller has matched it yet) still gets the first
# batches. With volatile durability a CI run lost the first two samples messages and stalled at step 29.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Per-trial results: transient local, so a late subscriber (the orchestrator, a user) still gets them.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /robot_description as robot_state_publisher offers it: reliable, transient local, keep last 1.
DESCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
