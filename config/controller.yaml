# controller: PD + feed-forward + friction compensation on the estimate, saturated, with a watchdog.
# Runtime-changeable: gains, torque_limit, compensation switches, timeouts, input rules, diagnostics_period.
# Every parameter, its range and meaning: docs/ros_interface.md.
controller:
  ros__parameters:
    joint_name: motor_joint
    kp: 144.0                    # N m/rad (omega_n = 120 rad/s, zeta = 0.7 on J = 0.01)
    kd: 1.68                     # N m s/rad
    torque_limit: 5.0            # N m
    compensation: true
    compensation_velocity: estimate   # estimate | reference
    feedforward: true
    J: 0.01
    omega_s: 2.4                 # the estimator's Stribeck velocity
    amplitude: 2.8               # reference theta_r = A sin(2 pi fe t) sin(2 pi fc t)
    envelope_hz: 0.01
    carrier_hz: 1.0
    stale_timeout: 0.05          # s: no friction compensation past this estimate age
    zero_torque_timeout: 0.2     # s: zero torque past this
    max_estimate_age: 0.003      # s: an estimate stamped longer before the node clock gets zero torque (delay margin 6.1 ms); 0 = off
    alpha_wait: 0.02             # wall s an estimate waits for the friction estimate of its stamp
    watchdog_period: 0.01
    time_jump_threshold: 0.1     # s: a larger step back (or unexplained step forward) is a jump
    jump_confirmations: 3        # estimates continuing a jump before the reference restarts on it
    recovery_time: 0.2           # s fresh before friction compensation comes back (hysteresis)
    watchdog_log_period: 5.0     # wall s: at most one watchdog transition logged per period
    max_angle: 10000.0           # rad: larger |theta| estimates are dropped as implausible
    max_velocity: 1000.0         # rad/s
    alpha_min: [-1.0, -1.0, -0.1]   # plausible friction estimates [alpha0, alpha1 (N m), alpha2 (N m s/rad)]
    alpha_max: [10.0, 10.0, 1.0]
    diagnostics_period: 1.0
