# Parameters of the controller node (/controller), each at its declared default:
#   ros2 run impedance_learning controller_node --ros-args --params-file config/controller_node.yaml
# Written from impedance_learning/ros/parameters.py (change a default there) by
#   python -m impedance_learning.ros.reference --write
controller:
  ros__parameters:
    # scenario name (config/scenarios/NAME.yaml) or YAML path: every node of one cell must read the same
    #   one (read-only)
    scenario: smoke
    # random seed of the networks' initial weights; -1: the scenario's (must be the same for controller,
    #   learner and env_id) (range [-1, 2147483647]; read-only)
    seed: -1
    # learner (PCN, VCN, FCN): steps per batch of samples (N); -1: the scenario's (range [-1, 10000];
    #   read-only)
    schedule_batch: -1
    # learner: steps from a batch's last sample to the use of its weights (D); -1: the scenario's (range
    #   [-1, 10000]; read-only)
    schedule_delay: -1
    # env_id (EINs, grasp): steps per batch (N_e); -1: the scenario's (range [-1, 10000]; read-only)
    env_batch: -1
    # env_id: steps from a batch's last sample to the use of its weights (D_e); -1: the scenario's
    #   (range [-1, 10000]; read-only)
    env_delay: -1
    # publish reference, virtual reference, impedance and F_d every this many steps (range [1, 10000])
    publish_period: 10
    # name of the simulator node (its 'environment' parameter is set) (read-only)
    sim_node: /sim
    # true (lockstep): wait for the weights the schedule says are due; false (real time): never wait,
    #   use the newest of those that have arrived (taken after the answer to a state, one message per
    #   weights topic per state answered) (read-only)
    wait_for_weights: true
    # real time: when late, run the program on up to this many of the states the simulator published
    #   meanwhile (not answered: caught_up_states) before answering the newest, so that the program's
    #   steps stay the simulator's; older ones are skipped (skipped_states). 0: answer the newest only
    #   (range [0, 1000]; read-only)
    catch_up_states: 2
    # lockstep: after waiting this long [s, wall] for due weights (a learner died), go on with the last
    #   weights and stop waiting (weight_timeouts, WARN) (range [0.1, 3600])
    weight_timeout: 5.0
    # wall-clock period of /diagnostics [s] (range [0.05, 60])
    diagnostics_period: 1.0
    # run this process's Fast DDS threads (dds.*) under SCHED_BATCH: an arriving sample does not preempt
    #   the step loop, which takes what arrived at its next wake-up; false: the policy the process
    #   started with (read-only)
    dds_sched_batch: true
    # SCHED_FIFO priority (1-99) of the step loop's thread and of this process's Fast DDS threads, as
    #   ros2_control's thread_priority; 0: the default policy (then dds_sched_batch applies). Needs
    #   root, CAP_SYS_NICE or ulimit -r; without it a WARN and the default policy. impedance_cell run
    #   --realtime gives the controller 50 and the simulator 51 (range [0, 99]; read-only)
    loop_priority: 0
