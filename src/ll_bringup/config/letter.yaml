# The run configuration of the letter's experiment (Sec. IV), one section per node, keyed by node
# name in any namespace (/**/<node>), read by every node with --params-file (launch/sim.launch.xml
# passes it to each). The letter's runs differ only in controller_node's `controller`
# (rise_ll, rise_baseline, pd_ll; pd is the missing corner: PD without the lateral line).
#   ros2 run ll_sim sim_node --ros-args --params-file $(ros2 pkg prefix ll_bringup)/share/ll_bringup/config/letter.yaml

# Double gyre (eq. 18), 100 Hz, 60 s, lockstep, start at rest on eta_d(0).
/**/sim_node:
  ros__parameters:
    flow: double_gyre
    double_gyre: {A: 0.1, epsilon: 0.3, omega: 1.0}
    control_period: 0.01
    substeps: 1
    seed: 1
    duration: 60.0
    initial_state: [0.0, 0.0, 1.5707963267948966, 0.0, 0.0, 0.0]
    mode: lockstep
    command_timeout: 5.0
    wait_for: ["thrusters/command:1:0"]

# Quadratic least-squares fit of a1(x) through the five stations.
/**/fusion_node:
  ros__parameters:
    axial_fit: quadratic
    max_age: 0.5

# The letter's gains: K_s = 25, alpha = beta = Gamma = 1; PD gains: ours (README, "Assumptions").
/**/controller_node:
  ros__parameters:
    controller: rise_ll
    control_period: 0.01
    K_s: 25.0
    alpha: 1.0
    beta: 1.0
    Gamma: 1.0
    pd_kp: [4.0, 4.0, 0.5675]
    pd_kd: [16.0, 16.0, 2.27]
    trajectory_amplitude: 1.0
    trajectory_half_period: 10.0
    trajectory_heading: 1.5707963267948966
    input_sync: exact
