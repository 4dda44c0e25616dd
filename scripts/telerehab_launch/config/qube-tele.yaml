# qube-tele: two Quanser QUBEs, patient (master) and therapist (slave) sites joined by a
# delay channel (0.1 s each way), integral therapist model (4.19), torque synthesis
# direct / scaled / HTR (5.52-5.54); regions of Table 5.9, baseline of Table 7.1, 150 s.
# A standard ROS 2 parameter file (see qube-single.yaml). SI units, radians.
telerehab:
  ros__parameters:
    description: "1-DOF QUBE telerehabilitation, master + slave over a 0.1 s channel (Tables 5.9, 5.10, 6.7, 7.1, 7.2)"
    nodes: [master_plant, master_controller, reference, synthesis, channel, slave_plant, slave_controller, therapist, evaluator]
    thesis: "Tables 5.10/6.7: xi_max 2.8/2.4 deg; TP_max 1.0/1.0/0.0 Nm, TP_RMSE 0.2/0.9/0.0 Nm (alpha 1/alpha 3/HTR)"
    cases:   # case studies of Table 7.1 (--case N); HTR in the thesis
      "1":
        description: "patient profile K 0.5 Nm/rad, D 0.1 Nm s/rad"
        set: ["master_plant.patient.stiffness:=[0.5]", "master_plant.patient.damping:=[0.1]"]
      "2":
        description: "impedance model J 0.0066, K 5.332 (lower inertia, higher stiffness)"
        set: ["master_controller.impedance.inertia:=[0.0066]", "master_controller.impedance.stiffness:=[5.332]"]
      "3":
        description: "harmonic motion at pi/2 rad/s"
        set: ["reference.frequency:=[1.5707963267948966]"]
      "4":
        description: "delays 0.3 s each way"
        set: ["channel.m2s.mean:=0.3", "channel.s2m.mean:=0.3"]
      "5":
        description: "sensor noise variance x2"
        set: ["master_plant.noise.variance_scale:=2.0", "slave_plant.noise.variance_scale:=2.0"]

/**:
  ros__parameters:
    testbed: qube
    joint_names: [joint1]
    period: 0.001
    duration: 150.0
    bilateral_start: [100.0]   # region E per joint (synthesis, therapist, evaluator)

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
    tau_net_source: topic   # tau_net from the synthesis node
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
    scenario: qube-tele
    telepresence: true
    publish_period: 1.0

synthesis:
  ros__parameters:
    strategy: htr            # direct (5.52) | scaled (5.53) | htr (5.54)
    alpha: 3.0
    psi: [0.04]               # the top of the stable range of section 7.3 (docs/assumptions.md)
    psi_period: 0.001
    hysteresis: 0.2          # HTR exit band (docs/design.md)
    passthrough_hz: 0.0      # HTR: the literal law (exo-tele passes tau_p above 2 Hz)
    refl_max: [3.0]
    net_max: [3.0]

channel:
  ros__parameters:
    seed: 3
    m2s: {kind: constant, mean: 0.1, jitter: 0.0, maximum: 2.0, loss: none, policy: stamp_order}
    s2m: {kind: constant, mean: 0.1, jitter: 0.0, maximum: 2.0, loss: none, policy: stamp_order}

slave_plant:
  ros__parameters:
    # realtime: the QUBE loop tolerates tens of samples of delay (loop_delay_study.py),
    # so a late loop may catch up 10 ms of samples back to back (exo: none, the default)
    max_catch_up: 0.01
    seed: 2
    qube: {c1: 10.0, c2: 0.5, c3_ccw: 0.13, c3_cw: 0.15, coulomb_velocity: 0.01}
    patient: {stiffness: [0.848], damping: [0.2], rest: [0.0]}
    limits:
      torque_max: [5.0]
      human_torque_max: [5.0]   # therapist torque the slave plant applies at most
      position_min: [-3.1416]
      position_max: [3.1416]

slave_controller:
  ros__parameters:
    site: slave
    tau_net_source: zero    # stiff tracking of the delayed master motion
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

therapist:
  ros__parameters:
    source: integral         # integral (4.19) | evdev | joy
    gain: [0.2]            # K_t [Nm/(rad s)]: identified from Table 5.12 (docs/assumptions.md)
    torque_max: [3.0]
