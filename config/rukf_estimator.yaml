# rukf_estimator: iterated window UKF (or the paper's RUKF, or the UKF) on the encoder, state x = [theta, omega, alpha0, alpha1, alpha2].
# Defaults = FrictionEstimatorConfig's (the paper-report settings, with the alpha noise adaptation on at
# 10 s: docs/algorithms.md). Runtime-changeable: the noise levels, publish_window, time_jump_threshold,
# torque_wait, max_gap, max_publish_age, diagnostics_period.
# Every parameter, its range and meaning: docs/ros_interface.md.
rukf_estimator:
  ros__parameters:
    joint_name: motor_joint
    estimator: irukf             # irukf (iterated window UKF) | rukf (the paper's) | ukf
    backend: compiled            # compiled (numba kernels; the numpy path where numba is missing) | reference (numpy)
    horizon: 4
    iterations: 2                # irukf passes per sample (1 = the UKF)
    constrain_alpha: false       # true: alpha0..2 >= 0 (the bound-constrained estimate)
    J: 0.01
    omega_s: 2.4                 # 2.4 unbiased basis, 0.01 biased; the initial value with estimate_omega_s
    estimate_omega_s: false      # true: omega_s is estimated too (state log omega_s)
    log_omega_s_std: 2.75        # prior std of log omega_s (2.4 from 0.01 is 2 std)
    log_omega_s_noise_density: 1.0e-3   # random-walk rate of log omega_s (1/s)
    log_omega_s_memory: 10.0     # s of data that must support the variance of log omega_s and alpha1 (0 = off)
    omega_s_escape_trial: 10.0  # s
    omega_s_min: 1.0e-3          # bounds of the estimated omega_s (rad/s; estimate_omega_s)
    omega_s_max: 100.0
    dt: 0.001
    max_substep: 0.001
    counts_per_rev: 4096
    measurement_variance: 0.0    # 0 = encoder quantisation variance
    angle_noise_density: 1.0e-8
    velocity_noise_density: 0.01
    alpha_noise_density: [1.0e-4, 1.0e-4, 1.0e-6]
    alpha_noise_adaptation: 10.0  # s
    alpha_noise_max_scale: 1000.0
    initial_theta: 0.0
    initial_omega: 0.0
    initial_alpha: [0.15, 0.1, 0.01]
    initial_std: [0.01, 0.1, 0.3, 0.2, 0.02]
    sigma_alpha: 1.0
    sigma_beta: 2.0
    sigma_kappa: 0.0
    continuous_joint: false      # true: the position wraps at +-pi (unwrapped; never reset across a wrap)
    publish_window: false
    time_jump_threshold: 0.1     # s (at most 60)
    torque_source: auto          # effort (the encoder message's applied torque), command (the topic), auto: effort if present
                                 # (with effort the command topic is not subscribed)
    input_qos: reliable          # reliable | best_effort (matches BEST_EFFORT publishers too: a robot's /joint_states)
    torque_wait: 0.02            # wall s an encoder sample waits for the previous torque command
    input_period: 0.0            # s: the encoder stream's interval samples_missed counts against; 0 = learned
    max_gap: 30.0                # s (at most 60)
    max_publish_age: 0.02        # s: estimates of samples older than this on the node clock are not published (behind); 0 = off
    diagnostics_period: 1.0
