# Parameters of the learner node (/learner), each at its declared default:
#   ros2 run impedance_learning learner_node --ros-args --params-file config/learner_node.yaml
# Written from impedance_learning/ros/parameters.py (change a default there) by
#   python -m impedance_learning.ros.reference --write
learner:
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
    # directory of ~/save_checkpoint and ~/load_checkpoint (<dir>/<node>_<network>.npz; impedance_cell
    #   run: <run>/checkpoints)
    checkpoint_dir: checkpoints
    # with use_sim_time: the node's sim time is the step of the last sample received times dt (as env_id
    #   stamps its estimates), and the node does not subscribe to /clock (one reader fewer on a topic of
    #   every step; impedance_cell run sets it) (read-only)
    sim_time_from_samples: false
    # wall-clock period of /diagnostics [s] (range [0.05, 60])
    diagnostics_period: 1.0
