# controller_node, letter run "pd_ll" (Sec. IV-B): gains K_s = 25, alpha = beta = Gamma = 1.
/**:
  ros__parameters:
    controller: pd_ll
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
