# exo-single: the 2-DOF elbow-wrist exoskeleton with the patient arm as a second body
# coupled by the pHMI cuffs, ARII (Table 5.7) or RBFNN-I (Table 6.5), regions of
# Table 5.6, 150 s. A standard ROS 2 parameter file (see qube-single.yaml). SI units.
telerehab:
  ros__parameters:
    description: "2-DOF exoskeleton, single system (Tables 5.7, 5.8, 6.5, 6.6)"
    nodes: [master_plant, master_controller, reference, evaluator]
    thesis: "Tables 5.8/6.6: xi_max 0.5/0.3 (j1), 0.1/0.1 (j2) deg; q_d,imp peak 68.5 / 33.1 deg"

/**:
  ros__parameters:
    testbed: exo
    joint_names: [elbow, wrist]
    period: 0.001
    duration: 150.0

master_plant:
  ros__parameters:
    seed: 1
    substeps: 1
    exo:
      length: [0.270, 0.144]
      com: [0.206, 0.064]
      mass: [1.883, 0.690]
      inertia: [0.011, 0.001]
      viscous_friction: [0.1, 0.02]   # tau_d of (4.1), assumption (docs/assumptions.md)
    arm:
      length: [0.270, 0.150]
      com: [0.092, 0.075]
      mass: [0.903, 0.367]
      inertia: [0.005, 0.001]
    phmi:
      stiffness: [800.0, 266.667]
      damping: [10.0, 2.5]
      sensor_position: [0.2, 0.1]
    patient: {stiffness: [0.848, 0.424], damping: [0.2, 0.05], rest: [0.0, -0.7853981633974483]}
    limits:
      torque_max: [10.0, 5.0]
      position_min: [-0.3490658503988659, -1.2217304763960306]
      position_max: [2.792526803190927, 1.2217304763960306]

master_controller:
  ros__parameters:
    controller: arii
    adaptation_end: 48.0
    impedance: {inertia: [0.013, 0.013], damping: [0.667, 0.667], stiffness: [2.667, 2.667]}
    arii:
      gamma: [0.02, 1.0, 1.0]
      initial: [0.0, 0.0, 0.0]
      lam: [1.0, 4.0]
      kp: [8.0, 2.0]
      ki: [0.1, 0.1]
      kr: [0.01, 0.01]
      eps: [0.08, 0.08]
    rbfnn:
      lam: [1.0, 5.0]
      kp: [12.0, 1.0]
      ki: [0.1, 0.1]
      kr: [0.01, 0.01]
      eps: [0.08, 0.08]
      width: 20.0
      gamma_m: [1.0, 1.0, 1.0, 1.0, 1.0]
      gamma_c: [0.4, 0.4, 0.4, 0.4, 0.4]
      m_centers: [-1.0, -0.5, 0.0, 0.5, 1.0, -1.0, -0.5, 0.0, 0.5, 1.0]
      c_centers: [-1.0, -0.5, 0.0, 0.5, 1.0, -1.0, -0.5, 0.0, 0.5, 1.0,
                  -1.0, -0.5, 0.0, 0.5, 1.0, -1.0, -0.5, 0.0, 0.5, 1.0]
    safety:
      torque_max: [10.0, 5.0]
      position_min: [0.0, -0.7853981633974483]
      position_max: [1.5707963267948966, 0.7853981633974483]
      position_tolerance: 0.1745
      velocity_max: [10.0, 10.0]

reference:
  ros__parameters:
    amplitude: [0.7853981633974483, 0.7853981633974483]
    frequency: [0.7853981633974483, 0.7853981633974483]
    offset: [0.7853981633974483, 0.0]
    oscillation_end: 48.0
    step_start: [60.0, 120.0]
    step_count: [4.0, 1.0]
    step_size: [0.39269908169872414, 1.5707963267948966]
    step_interval: [8.5, 8.5]
    step_ramp: [4.0, 4.0]

evaluator:
  ros__parameters:
    scenario: exo-single
    publish_period: 1.0
