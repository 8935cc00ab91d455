"""Discontinuous dynamics (paper Section 2): Filippov field and integrator, Stribeck friction, the DC
motor plant, its encoder and the estimator's process model. numpy/scipy only."""
from .encoder import Encoder
from .filippov import DiscontinuitySurface, FieldEvaluation, FilippovSystem, integrate_fixed_step
from .friction import StribeckFriction, friction_torque, stribeck_basis
from .motor import MotorParameters, MotorPlant, motor_eps_max, motor_filippov_system
from .motor_constants import BIASED_OMEGA_S, MOTOR, MotorConstants
from .process_model import MotorProcessModel

__all__ = [
    'DiscontinuitySurface', 'FieldEvaluation', 'FilippovSystem', 'integrate_fixed_step',
    'StribeckFriction', 'friction_torque', 'stribeck_basis',
    'MotorParameters', 'MotorPlant', 'motor_eps_max', 'motor_filippov_system',
    'Encoder', 'MotorProcessModel', 'MOTOR', 'MotorConstants', 'BIASED_OMEGA_S',
]
