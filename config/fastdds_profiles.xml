<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings of the cell's processes (impedance_learning/dds.py points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless it is already set). Writer-side timings only: no QoS policy that matching depends on is
  changed, so `ros2 topic echo` and other tools without this file still match every topic.

  Why (docs/method.md, "Speed of the node graph"): with Fast DDS's defaults, every sample sent to a reliable
  reader in another process restarts that reader's nack-suppression timer (duration 0), which wakes the
  writer's event thread once per sample per reader, and a writer whose keep-last history is full
  piggybacks a heartbeat on every sample, which makes every reader answer with an ACKNACK. At 1 kHz and
  three to four per-step topics that was 7-10 extra thread wake-ups per step in the simulator and 5 in
  the controller, on the CPU the lockstep loop runs on.
  - nackSupressionDuration 50 ms: the timer is restarted only once it has fired, so a reader costs at most
    about 40 wake-ups per second instead of one per sample. A NACK for a sample sent less than 50 ms
    before is ignored; the reader repeats it at the next heartbeat.
  - disable_heartbeat_piggyback + heartbeatPeriod 100 ms: readers acknowledge ten times a second. A keep-last
    1000 history holds 1 s of samples at 1 kHz, so a sample lost in transport is still there to resend.
  - The participant's announcement period (leaseAnnouncement) 250 ms instead of 3 s: a participant that joins
    the running cell (`ros2 topic list`, Foxglove's bridge, a test's probe) learns of each node's participant
    from that node's next announcement; with 3 s a newcomer took 0.2-3.2 s to see the whole graph (median
    2.8 s during a lockstep run, bench/discovery.py), longer than the CLI's 0.5 s of discovery.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="impedance_learning_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="impedance_learning_writer" is_default_profile="true">
      <qos>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
        <nackSupressionDuration><sec>0</sec><nanosec>50000000</nanosec></nackSupressionDuration>
      </times>
    </data_writer>
  </profiles>
</dds>
