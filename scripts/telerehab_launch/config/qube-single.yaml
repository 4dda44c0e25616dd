# qube-single: one Quanser QUBE with a virtual Kelvin-Voigt patient, ARII (Table 5.2) or
# RBFNN-I (Table 6.1), regions of Table 5.1, 150 s. A standard ROS 2 parameter file:
# each top-level key is a node name ("/**" applies to every node); the `telerehab`
# section is read by the launcher only. SI units, radians.
telerehab:
  ros__parameters:
    description: "1-DOF QUBE, single system (Tables 5.2, 5.3, 6.1, 6.2)"
    nodes: [master_plant, master_controller, reference, evaluator]
    thesis: "Tables 5.3/6.2: xi_max 2.4/2.1 deg, xi_rmse 0.7/0.7 deg, q_d,imp peak 68.2 deg"

/**:
  ros__parameters:
    testbed: qube
    joint_names: [joint1]
    period: 0.001
    duration: 150.0

master_plant:
  ros__parameters:
    # realtime: the QUBE loop tolerates tens of samples of delay (loop_delay_study.py),
    # so a late loop may catch up 10 ms of samples back to back (exo: none, the default)
    max_catch_up: 0.01
    seed: 1
    qube: {c1: 10.0, c2: 0.5, c3_ccw: 0.13, c3_cw: 0.15, coulomb_velocity: 0.01}
    patient: {stiffness: [0.848], damping: [0.2], rest: [0.0]}
    limits:
      torque_max: [5.0]
      position_min: [-3.1416]
      position_max: [3.1416]

master_controller:
  ros__parameters:
    controller: arii
    adaptation_end: 48.0
    impedance: {inertia: [0.013], damping: [0.667], stiffness: [2.667]}
    arii:
      gamma: [2.0, 2.0]
      initial: [0.0, 0.0]
      lam: [4.0]
      kp: [1.0]
      ki: [0.1]
      kr: [0.01]
      eps: [0.08]
    rbfnn:
      lam: [5.0]
      kp: [1.0]
      ki: [0.1]
      kr: [0.01]
      eps: [0.08]
      width: 20.0
      gamma_m: [0.05, 0.05, 0.05, 0.05, 0.05]
      gamma_c: [0.06, 0.06, 0.06, 0.06, 0.06]
      m_centers: [-1.0, -0.5, 0.0, 0.5, 1.0]
      c_centers: [-1.0, -0.5, 0.0, 0.5, 1.0, -1.0, -0.5, 0.0, 0.5, 1.0]
    safety:
      torque_max: [5.0]
      position_min: [0.0]
      position_max: [1.5707963267948966]
      position_tolerance: 0.1745
      velocity_max: [10.0]

reference:
  ros__parameters:
    amplitude: [0.7853981633974483]
    frequency: [0.7853981633974483]
    offset: [0.7853981633974483]
    oscillation_end: 48.0
    step_start: [60.0]
    step_count: [4.0]
    step_size: [0.39269908169872414]
    step_interval: [8.5]
    step_ramp: [4.0]

evaluator:
  ros__parameters:
    scenario: qube-single
    publish_period: 1.0
