"""Default topic names of the rukf_ros graph (docs/ros_interface.md); remap them with ``-r``."""

ENCODER = '/motor/encoder'
TRUE_STATE = '/motor/true_state'
TORQUE_COMMAND = '/motor/torque_command'
STATE_ESTIMATE = '/rukf/state_estimate'
FRICTION_PARAMETERS = '/rukf/friction_parameters'
SMOOTHED_WINDOW = '/rukf/smoothed_window'
REFERENCE = '/controller/reference'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: What a recording of the closed loop holds by default.
RECORDED = (ENCODER, TRUE_STATE, TORQUE_COMMAND, STATE_ESTIMATE, FRICTION_PARAMETERS, REFERENCE,
            DIAGNOSTICS, CLOCK)
