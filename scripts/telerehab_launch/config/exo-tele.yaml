# exo-tele: two 2-DOF elbow-wrist exoskeletons (patient arm on the master), joined by a
# delay channel (0.1 s each way), integral therapist model (4.19), torque synthesis
# direct / scaled / HTR (5.52-5.54); regions of Table 5.11, baseline of Table 7.3, 150 s.
# A standard ROS 2 parameter file (see exo-single.yaml). SI units, radians.
telerehab:
  ros__parameters:
    description: "2-DOF exoskeleton telerehabilitation, master + slave over a 0.1 s channel (Tables 5.11, 5.12, 6.9, 7.3-7.5)"
    nodes: [master_plant, master_controller, reference, synthesis, channel, slave_plant, slave_controller, therapist, evaluator]
    thesis: "Tables 5.12/6.9: j1 TP_max 1.0/1.0/0.0 Nm, TP_RMSE 0.4/0.9/0.0; j2 TP_max 0.6/0.6/0.0, TP_RMSE 0.3/0.5/0.0 (alpha 1/alpha 3/HTR)"
    cases:   # case studies of Table 7.3 (--case N); HTR in the thesis
      "1":
        description: "patient profile K [0.424, 0.212], D [0.1, 0.025]"
        set: ["master_plant.patient.stiffness:=[0.424, 0.212]", "master_plant.patient.damping:=[0.1, 0.025]"]
      "2":
        description: "impedance model J 0.0067, K 5.332 (lower inertia, higher stiffness)"
        set: ["master_controller.impedance.inertia:=[0.0067, 0.0067]", "master_controller.impedance.stiffness:=[5.332, 5.332]"]
      "3":
        description: "harmonic motion at pi/2 rad/s"
        set: ["reference.frequency:=[1.5707963267948966, 1.5707963267948966]"]
      "4":
        description: "delays 0.3 s each way"
        set: ["channel.m2s.mean:=0.3", "channel.s2m.mean:=0.3"]
      "5":
        description: "sensor noise variance x2"
        set: ["master_plant.noise.variance_scale:=2.0", "slave_plant.noise.variance_scale:=2.0"]

/**:
  ros__parameters:
    testbed: exo
    joint_names: [elbow, wrist]
    period: 0.001
    duration: 150.0
    bilateral_start: [100.0, 126.0]   # region E per joint (synthesis, therapist, evaluator)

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
    tau_net_source: topic   # tau_net from the synthesis node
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
    scenario: exo-tele
    telepresence: true
    publish_period: 1.0

synthesis:
  ros__parameters:
    strategy: htr            # direct (5.52) | scaled (5.53) | htr (5.54)
    alpha: 3.0
    psi: [0.04, 0.04]         # the top of the stable range of section 7.3 (docs/assumptions.md)
    psi_period: 0.001
    hysteresis: 0.2          # HTR exit band (docs/design.md)
    passthrough_hz: 2.0      # HTR: tau_p above 2 Hz passes (docs/design.md)
    refl_max: [3.0, 3.0]
    net_max: [3.0, 3.0]

channel:
  ros__parameters:
    seed: 3
    m2s: {kind: constant, mean: 0.1, jitter: 0.0, maximum: 2.0, loss: none, policy: stamp_order}
    s2m: {kind: constant, mean: 0.1, jitter: 0.0, maximum: 2.0, loss: none, policy: stamp_order}

slave_plant:
  ros__parameters:
    seed: 2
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

slave_controller:
  ros__parameters:
    site: slave
    tau_net_source: zero    # stiff tracking of the delayed master motion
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

therapist:
  ros__parameters:
    source: integral         # integral (4.19) | evdev | joy
    gain: [0.2, 0.2]       # K_t [Nm/(rad s)]: identified from Table 5.12 (docs/assumptions.md)
    torque_max: [3.0, 3.0]
