# sim_node in the letter's scenario (Sec. IV): double gyre, 100 Hz, 60 s, lockstep, start at rest on eta_d(0).
# ros2 run ll_sim sim_node --ros-args --params-file $(ros2 pkg prefix ll_sim)/share/ll_sim/config/letter.yaml
/**:
  ros__parameters:
    flow: double_gyre
    flow_A: 0.1
    flow_epsilon: 0.3
    flow_omega: 1.0
    control_period: 0.01
    substeps: 1
    seed: 1
    duration: 60.0
    initial_state: [0.0, 0.0, 1.5707963267948966, 0.0, 0.0, 0.0]
    mode: lockstep
    command_timeout: 5.0
    wait_for: ["thrusters/command:1:0"]
