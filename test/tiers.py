"""The test tiers: which markers each test module's tests get (conftest.py applies them at collection).

Markers (registered in setup.cfg):

* ``slow``: a test (or a module of tests) that takes seconds; ``scripts/test.sh --fast`` leaves them out.
* ``integration``: starts ROS 2 nodes talking over DDS, node processes or a whole graph.
* ``fuzz``: feeds hypothesis-generated input.

Every test module is listed, even with no marker, so that a new one cannot escape the tiers unnoticed
(test_tiers.py checks it). ``TEST_MARKERS`` marks single tests of a module whose other tests are fast.
The sizes come from ``scripts/test.sh --durations=60``: a test of a few seconds or a module of tens of seconds
is slow; the fast tier runs in about a minute on a quiet machine.
"""
SLOW = ('slow',)
INTEGRATION = ('integration',)
FUZZ = ('fuzz',)

MODULE_MARKERS = {
    'test_backlog': (),
    'test_bag_cli': (),
    'test_bag_format': (),
    'test_bag_fuzz': SLOW + FUZZ,
    'test_bag_play': INTEGRATION,
    'test_bag_recover': (),
    'test_bag_reference': SLOW,
    'test_bag_replay_speed': SLOW,
    'test_blas_threads': (),
    'test_bound_escape': (),
    'test_bootstrap': SLOW + INTEGRATION,
    'test_cdr': (),
    'test_closed_loop_e2e': SLOW + INTEGRATION,
    'test_command_line': (),
    'test_compiled_core': SLOW,
    'test_composition': SLOW + INTEGRATION,
    'test_control_law': (),
    'test_control_reference': (),
    'test_control_supervisor': (),
    'test_controller_diagnostics': INTEGRATION,
    'test_docs': (),
    'test_drive': (),
    'test_dynamics_chattering': (),
    'test_dynamics_filippov': (),
    'test_dynamics_filippov_field': (),
    'test_dynamics_filippov_fuzz': SLOW + FUZZ,
    'test_dynamics_motor': (),
    'test_dynamics_omega_s_layout': (),
    'test_estimation_bounds': (),
    'test_estimation_constraints': (),
    'test_estimation_input': (),
    'test_estimation_linear_measurement': (),
    'test_estimator_settings': (),
    'test_experiment_cli': SLOW,
    'test_experiment_closed_loop': SLOW,
    'test_experiment_figures': SLOW,
    'test_friction_estimator': (),
    'test_friction_estimator_batch': (),
    'test_fused_stall': SLOW + INTEGRATION,
    'test_fused_loop': (),
    'test_fuzz_estimator_node': SLOW + FUZZ,
    'test_fuzz_nodes': SLOW + FUZZ,
    'test_fuzz_omega_s_glitch': SLOW + FUZZ,
    'test_fuzz_recorder': SLOW + FUZZ,
    'test_input_rates': (),
    'test_input_rules': (),
    'test_install_layout': SLOW + INTEGRATION,
    'test_iterated_contract': (),
    'test_iterated_friction_estimator': (),
    'test_iterated_linear_gaussian': (),
    'test_iterated_nonlinear': (),
    'test_late_commands': SLOW,
    'test_layering': (),
    'test_lint': (),
    'test_loop_delay': (),
    'test_namespaces': INTEGRATION,
    'test_never_deaf': SLOW + INTEGRATION,
    'test_node_controller': INTEGRATION,
    'test_node_estimator': INTEGRATION,
    'test_node_interface': INTEGRATION,
    'test_node_motor_sim': INTEGRATION,
    'test_node_parameters': (),
    'test_node_processes': SLOW + INTEGRATION,
    'test_noise_tuning': SLOW,
    'test_omega_s_estimation': SLOW,
    'test_omega_s_study': SLOW,
    'test_pacer': (),
    'test_parameter_memory': SLOW,
    'test_noise_adaptation': SLOW,
    'test_projection_consistency': SLOW,
    'test_publish_gate': (),
    'test_recorder': SLOW + INTEGRATION,
    'test_recorder_sim_time': INTEGRATION,
    'test_report_provenance': SLOW,
    'test_robot_e2e': SLOW + INTEGRATION,
    'test_robot_honesty': INTEGRATION,
    'test_robot_joint_states': INTEGRATION,
    'test_robot_omega_s': SLOW,
    'test_robot_qos': INTEGRATION,
    'test_ros_interface_doc': (),
    'test_rukf_linear_gaussian': (),
    'test_runner_errors': SLOW + INTEGRATION,
    'test_runner_help': (),
    'test_runner_lifeline': SLOW + INTEGRATION,
    'test_runner_monitor': INTEGRATION,
    'test_runner_prefix': (),
    'test_runner_summary': (),
    'test_shared_clock': SLOW + INTEGRATION,
    'test_sigma_points': (),
    'test_tiers': (),
    'test_two_hosts': SLOW + INTEGRATION,
    'test_ukf': (),
}

# module -> {test function (all its parameter sets) -> markers added to the module's}
TEST_MARKERS = {
    'test_bound_escape': {
        'test_what_is_published_is_the_incumbents_until_a_challenger_wins': SLOW,
        'test_the_default_estimator_leaves_the_upper_bound_after_an_effort_glitch': SLOW,
    },
    'test_docs': {
        'test_the_readme_example_prints_what_the_readme_says': SLOW,
    },
    'test_bag_play': {
        'test_lock_step_play_into_a_live_estimator_reproduces_the_recorded_estimates': SLOW,
    },
    'test_bag_format': {
        'test_mcap_reader_decodes_every_message_with_ros2_support': SLOW,
        'test_split_by_size_and_duration_gives_a_multi_file_bag_both_readers_accept': SLOW,
    },
    'test_dynamics_filippov': {
        'test_general_filippov_integrator_matches_fast_path_on_stick_slip': SLOW,
        'test_two_surfaces_sliding_on_each_and_on_their_corner_match_event_driven_reference': SLOW,
        'test_corner_of_an_attracting_and_a_repelling_surface_slides_on_one_and_leaves_the_other': SLOW,
        'test_narrow_corner_is_reached_in_one_step_and_followed_along_the_intersection': SLOW,
        'test_states_in_the_band_of_a_repelling_surface_leave_it_and_converge_to_the_reference': SLOW,
    },
    'test_dynamics_motor': {
        'test_plant_fast_path_equals_general_filippov_integration': SLOW,
    },
    'test_loop_delay': {
        'test_delay_margin_separates_decaying_from_growing_loops': SLOW,
        'test_a_drive_that_brakes_on_timeout_stops_the_motor_instead_of_letting_it_coast': SLOW,
        'test_late_commands_beyond_the_margin_oscillate_unless_the_drive_refuses_them': SLOW,
    },
    'test_estimation_bounds': {
        'test_constrained_start_up_from_a_wrong_prior_is_closer_to_the_truth': SLOW,
    },
    'test_input_rules': {
        'test_the_reference_run_is_healthy_throughout': SLOW,
        'test_a_cold_start_at_any_speed_up_to_50_rad_s_is_within_spec_after_the_bound': SLOW,
    },
    'test_node_controller': {
        'test_burst_and_gap': SLOW,
    },
    'test_node_estimator': {
        'test_burst_of_1000_messages': SLOW,
    },
    'test_node_parameters': {
        'test_node_process_exits_non_zero_with_one_line_naming_the_parameter': SLOW + INTEGRATION,
        'test_bad_arguments_end_the_process_with_one_line_and_exit_code_2': SLOW + INTEGRATION,
        'test_a_started_node_logs_one_info_line_with_what_it_runs': SLOW + INTEGRATION,
    },
    'test_robot_joint_states': {
        'test_seven_joint_stream_estimates_the_named_joint_from_its_effort': SLOW,
    },
}


def markers_of(module: str, test: str) -> tuple:
    """The markers of test function ``test`` of test module ``module`` (file name without .py)."""
    return MODULE_MARKERS.get(module, ()) + TEST_MARKERS.get(module, {}).get(test, ())
