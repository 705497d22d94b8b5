# Parameters of the recorder node (/recorder), each at its declared default:
#   ros2 run impedance_learning recorder --ros-args --params-file config/recorder.yaml
# Written from impedance_learning/ros/parameters.py (change a default there) by
#   python -m impedance_learning.ros.reference --write
recorder:
  ros__parameters:
    # bag directory to write (must not exist or be empty); required (read-only)
    output: ""
    # recording profile: which topics to record (ros/interfaces.py; topics not of the cell, /rosout
    #   among them, always): lean (what report, play, render and Foxglove's view read: every topic but
    #   the samples and weights streams); all (every topic) (one of lean, all; read-only)
    profile: lean
    # wall-clock period at which the chunk in progress is written out; a kill -9 loses at most this much
    #   of what the recorder had taken from its queues [s] (range [0.05, 60]; read-only)
    flush_period: 0.5
    # wall-clock period at which queued messages are taken and written, in the order they arrived; each
    #   topic's queue holds 1000 [s] (range [0.0005, 0.5]; read-only)
    take_period: 0.005
    # wall-clock period of /diagnostics [s] (range [0.05, 60])
    diagnostics_period: 1.0
