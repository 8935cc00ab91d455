# controller: PD + feed-forward + friction compensation on the estimate, saturated, with a watchdog.
# Runtime-changeable: gains, torque_limit, compensation switches, timeouts, diagnostics_period.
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
    alpha_wait: 0.02             # wall s an estimate waits for the friction estimate of its stamp
    watchdog_period: 0.01
    time_jump_threshold: 0.1
    diagnostics_period: 1.0
