"""The trajectory generator: Hopf oscillators, gaits, parameter scaling, reference speed."""

from hopftrack.tg.gaits import GAITS, gait_offsets, initial_state, phase_angle
from hopftrack.tg.generator import HopfTG, TGConfig
from hopftrack.tg.hopf import hopf_derivative, hopf_omega, hopf_step, joint_offsets, joint_signals, stance
from hopftrack.tg.params import GO1_SCALING, PAPER_SCALING, SCALINGS, TGScaling, reference_speed

__all__ = [
    "GAITS", "GO1_SCALING", "HopfTG", "PAPER_SCALING", "SCALINGS", "TGConfig", "TGScaling",
    "gait_offsets", "hopf_derivative", "hopf_omega", "hopf_step", "initial_state",
    "joint_offsets", "joint_signals", "phase_angle", "reference_speed", "stance",
]
