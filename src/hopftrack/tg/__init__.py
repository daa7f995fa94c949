"""The trajectory generator's configuration section and checked oscillators; the equations
themselves are the controller core's (``hopftrack.control``: hopf, gaits, params), named here too."""

from hopftrack.control.gaits import GAITS, gait_offsets, initial_state, phase_angle
from hopftrack.control.hopf import hopf_derivative, hopf_omega, hopf_step, joint_offsets, joint_signals, stance
from hopftrack.control.params import GO1_SCALING, PAPER_SCALING, SCALINGS, TGScaling, reference_speed
from hopftrack.tg.generator import HopfTG, TGConfig

__all__ = [
    "GAITS", "GO1_SCALING", "HopfTG", "PAPER_SCALING", "SCALINGS", "TGConfig", "TGScaling",
    "gait_offsets", "hopf_derivative", "hopf_omega", "hopf_step", "initial_state",
    "joint_offsets", "joint_signals", "phase_angle", "reference_speed", "stance",
]
