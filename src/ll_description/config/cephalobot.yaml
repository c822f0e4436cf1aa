# CephaloBot: the one description of the vehicle, its lateral line and its thrusters.
# Every node and every offline script reads this file (ll_sensors.core.vehicle.load_vehicle).
# SI units. Frames (REP-103): base_link x forward, y left (port), z up, origin at the centre of
# volume (letter Fig. 3a); odom x east, y north, z up, yaw psi counter-clockwise from x.
# A port's azimuth alpha is measured in the base_link y-z plane from +y (port side) towards +z,
# so its outward normal is n = [0, cos(alpha), sin(alpha)] (letter eq. 10).

vehicle:
  mass: 16.0                 # m [kg] (letter, Sec. IV-A-1)
  inertia_z: 2.27            # I_z [kg m^2] (letter)
  added_mass:                # letter, from [43]; magnitudes, as the letter writes M = diag(m + X_udot, ...)
    X_udot: 0.52             # [kg]
    Y_vdot: 1.97             # [kg]
    N_rdot: 0.0021           # [kg m^2]
  hull_diameter: 0.15        # D [m] (DESIGN.md)
  # hull_length: L [m]. Left out on purpose: it follows from neutral buoyancy, rho*pi*R^2*L = m
  # (0.9054 m with the values here). Give it to override.
  depth: 2.0                 # depth of the centre of volume below the surface [m]; sets the hydrostatic head
  surge_drag_coefficient: 0.3  # C_x on the frontal area pi R^2 (streamlined nose; Hoerner, Fluid-Dynamic Drag)
  # Cross-flow drag per unit length is k * (1/2) rho D C_D(Re) V|V|. k = 1 is eq. 13 and eq. 16/17
  # (projected area D L); the letter's eq. 14 prints (1/2) rho R, i.e. k = 0.5. README, "Assumptions".
  crossflow_drag_factor: 1.0

water:
  density: 1000.0            # rho [kg/m^3]
  kinematic_viscosity: 1.0e-6  # nu [m^2/s]
  gravity: 9.81              # g [m/s^2]
  atmospheric_pressure: 101325.0  # [Pa], at the surface

lateral_line:
  # Each module measures its port's pressure minus the pressure of one common reference port.
  reference_port: {x: 0.0, azimuth_deg: 90.0}   # top of the hull, midships
  # module_id: [x (m), azimuth (deg)]. Two rings of six (bow, stern) and six modules on the two
  # sway sides (azimuth 0 = port, 180 = starboard) at three stations between them (letter Fig. 3c).
  modules:
    0: [0.35, 0.0]
    1: [0.35, 60.0]
    2: [0.35, 120.0]
    3: [0.35, 180.0]
    4: [0.35, 240.0]
    5: [0.35, 300.0]
    6: [-0.35, 0.0]
    7: [-0.35, 60.0]
    8: [-0.35, 120.0]
    9: [-0.35, 180.0]
    10: [-0.35, 240.0]
    11: [-0.35, 300.0]
    12: [0.175, 0.0]
    13: [0.175, 180.0]
    14: [0.0, 0.0]
    15: [0.0, 180.0]
    16: [-0.175, 0.0]
    17: [-0.175, 180.0]
  # Differential-pressure sensor: a +-10 inH2O (+-2488 Pa) digital module with a 14-bit output over
  # 80 % of its counts (Honeywell TruStability HSC/SSC class). See README, "Assumptions".
  sensor:
    full_scale: 2488.0       # [Pa], readings clip at +-full_scale
    resolution: 0.38         # quantization step [Pa] (4976 Pa / 13107 counts)
    noise_std: 1.0           # white noise [Pa]
    bias_std: 0.5            # residual offset after the in-water zero calibration [Pa], one draw per module
    rate: 100.0              # sample rate [Hz]

thrusters:
  # Body-frame force direction [x, y] and point of action [x, y] (m); force limits (N).
  # The four vortex-ring thrusters (VRTs) each jet through one side port, so each pushes one way
  # only: "vrt_bow_port" exhausts to starboard and pushes the bow towards port (+y).
  # The order here is the order of thrusters/command (sensor_msgs/JointState).
  # esc: the thruster bus's calibration, which the thruster driver inverts (ll_thrusters; ThrustCurve
  # in ll_description/core/vehicle.py): thrust k_forward s^2 forward, -k_reverse s^2 in reverse, s the
  # normalised speed past the throttle deadband, spun up with time_constant. Assumed figures (a
  # 12 N-class propeller, VRTs one-way); measure them on the bench (docs/hardware.md).
  - {name: propeller,           position: [-0.45, 0.0], direction: [1.0, 0.0],  min: -10.0, max: 10.0,
     esc: {k_forward: 12.0, k_reverse: 10.5, deadband: 0.05, max_speed: 3000.0, time_constant: 0.08}}
  - {name: vrt_bow_port,        position: [0.30, 0.0],  direction: [0.0, 1.0],  min: 0.0,   max: 10.0,
     esc: {k_forward: 11.0, k_reverse: 11.0, deadband: 0.08, max_speed: 4000.0, time_constant: 0.05}}
  - {name: vrt_bow_starboard,   position: [0.30, 0.0],  direction: [0.0, -1.0], min: 0.0,   max: 10.0,
     esc: {k_forward: 11.0, k_reverse: 11.0, deadband: 0.08, max_speed: 4000.0, time_constant: 0.05}}
  - {name: vrt_stern_port,      position: [-0.30, 0.0], direction: [0.0, 1.0],  min: 0.0,   max: 10.0,
     esc: {k_forward: 11.0, k_reverse: 11.0, deadband: 0.08, max_speed: 4000.0, time_constant: 0.05}}
  - {name: vrt_stern_starboard, position: [-0.30, 0.0], direction: [0.0, -1.0], min: 0.0,   max: 10.0,
     esc: {k_forward: 11.0, k_reverse: 11.0, deadband: 0.08, max_speed: 4000.0, time_constant: 0.05}}

limits:
  # What CephaloBot cannot do, so what its controller refuses to believe: an odom or a lateral-line
  # wrench beyond these is refused before it touches the control law (a navigation glitch, a
  # corrupt message). Five 10 N thrusters move the 16 kg hull at well under 1 m/s.
  max_speed: 2.0             # planar speed [m/s]
  max_yaw_rate: 3.0          # [rad/s]
  max_position_jump: 0.5     # [m] between two accepted odom samples, beyond max_speed * dt
  max_force: 200.0           # planar force of the lateral line [N] (the letter's peak is 15 N)
  max_moment: 100.0          # its yaw moment [N m]
