# Calibration of the real lateral-line modules, read by module_driver.
# channel (bus order in the frame) -> module_id of the vehicle YAML, and per module the linear
# calibration  differential_pressure [Pa] = gain * (raw_counts - offset).
# Defaults: a +-2488 Pa sensor with a 14-bit output over 10..90 % of its counts (1638..14746):
#   gain = 4976 Pa / 13108 counts = 0.37961 Pa/count, offset = 8192 counts (zero).
# `port` [x m, azimuth deg] is what was measured on the hull; the driver refuses to start if it
# disagrees with the vehicle YAML (the one source of the geometry) by more than port_tolerance.
port_tolerance: 0.005
default: {offset: 8192.0, gain: 0.37961}
channels:
  - {module_id: 0, port: [0.35, 0.0]}
  - {module_id: 1, port: [0.35, 60.0]}
  - {module_id: 2, port: [0.35, 120.0]}
  - {module_id: 3, port: [0.35, 180.0]}
  - {module_id: 4, port: [0.35, 240.0]}
  - {module_id: 5, port: [0.35, 300.0]}
  - {module_id: 6, port: [-0.35, 0.0]}
  - {module_id: 7, port: [-0.35, 60.0]}
  - {module_id: 8, port: [-0.35, 120.0]}
  - {module_id: 9, port: [-0.35, 180.0]}
  - {module_id: 10, port: [-0.35, 240.0]}
  - {module_id: 11, port: [-0.35, 300.0]}
  - {module_id: 12, port: [0.175, 0.0]}
  - {module_id: 13, port: [0.175, 180.0]}
  - {module_id: 14, port: [0.0, 0.0]}
  - {module_id: 15, port: [0.0, 180.0]}
  - {module_id: 16, port: [-0.175, 0.0]}
  - {module_id: 17, port: [-0.175, 180.0]}
