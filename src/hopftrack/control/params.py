"""TG parameters: the policy's affine scaling and the computable reference speed.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import dataclasses

import numpy as np


def clip(x, lo, hi):
    """``np.clip(x, lo, hi)``'s values (NaN stays NaN, a bound wins a tie) as two ufunc calls,
    without ``np.clip``'s Python-side cost (several times the arithmetic on a robot's few values)."""
    return np.minimum(hi, np.maximum(lo, x))


@dataclasses.dataclass(frozen=True)
class TGScaling:
    """Maps the policy's TG actions in [-1, 1] to physical parameters.

    ``A_h' = a0 + a1 |A_h|`` (rad) and ``T' = t0 + t1 |T|`` (s): the paper's affine form.
    """

    a0: float
    a1: float
    t0: float
    t1: float

    def amplitude(self, action):
        return self.a0 + self.a1 * np.abs(clip(action, -1.0, 1.0))

    def period(self, action):
        return self.t0 + self.t1 * np.abs(clip(action, -1.0, 1.0))

    @property
    def amplitude_range(self) -> tuple[float, float]:
        return self.a0, self.a0 + self.a1

    @property
    def period_range(self) -> tuple[float, float]:
        return self.t0, self.t0 + self.t1


#: The paper's constants, for its robot: A_h' in [0.1, 0.3] rad, T' in [0.4, 1.0] s.
PAPER_SCALING = TGScaling(a0=0.1, a1=0.2, t0=0.4, t1=0.6)
#: Our Go1's constants, chosen from the measured TG speed map (docs/tg.md).
GO1_SCALING = TGScaling(a0=0.08, a1=0.27, t0=0.25, t1=0.25)
#: The whole speed range 0-1.5 m/s (docs/tg.md): A_h' from 0 (standing, with the unit-radius
#: oscillator) to 0.40 rad, T' 0.22-0.50 s: v_ref 0 to 1.85 m/s.
GO1_WIDE_SCALING = TGScaling(a0=0.0, a1=0.40, t0=0.22, t1=0.28)
#: The default since the sweep (docs/sweep.md): go1_wide with the top amplitude 0.36 rad, the best
#: trial's; v_ref 0 to 1.70 m/s.
GO1_TUNED_SCALING = TGScaling(a0=0.0, a1=0.36, t0=0.22, t1=0.28)
SCALINGS = {"go1": GO1_SCALING, "go1_wide": GO1_WIDE_SCALING, "go1_tuned": GO1_TUNED_SCALING,
            "paper": PAPER_SCALING}


def reference_speed(amplitude, period, beta, link_length, theta0):
    """Computable reference speed of the TG.

    ``v_ref = S / (beta T) = 4 l cos(theta0) sin(A_h) / (beta T)``: with the knee held at its
    nominal ``-2 theta0`` in stance, the foot's fore-aft position is ``-2 l cos(theta0) sin(d)``
    for a thigh offset ``d``, so a stance that sweeps ``d`` from ``-A_h`` to ``+A_h`` moves the
    foot by the stride ``S = 4 l cos(theta0) sin(A_h)`` in ``beta T`` (docs/tg.md derives it).
    """
    return 4.0 * link_length * np.cos(theta0) * np.sin(amplitude) / (beta * period)


@dataclasses.dataclass(frozen=True)
class TGParams:
    """The TG's constants as the controller runs them (built from the ``env.tg`` section, or read
    from an export's ``controller.json``): duty factor ``beta``, knee lift ``A_k``
    (``knee_amplitude``), the gait's per-leg ``phase_offsets``, the Hopf constants, the
    oscillator form (``unit``: radius 1, signals scaled by A_h'; else the paper's radius A_h'),
    the knee-lift ramp, the start phase, the parameter ``box``, and ``lift_range`` (None: the
    knee lift is ``A_k``; [low, high] (rad): the policy sets it with an action of its own,
    :meth:`knee_lift`)."""

    beta: float
    knee_amplitude: float
    phase_offsets: tuple[float, float, float, float]
    alpha: float
    sharpness: float
    rk4_substeps: int
    unit: bool
    knee_lift_ramp: float
    start_phase: float
    box: TGScaling
    lift_range: tuple[float, float] | None = None

    @classmethod
    def from_dict(cls, d: dict) -> "TGParams":
        d = dict(d)
        d["box"] = TGScaling(**{k: float(d["box"][k]) for k in ("a0", "a1", "t0", "t1")})
        d["phase_offsets"] = tuple(float(v) for v in d["phase_offsets"])
        if d.get("lift_range") is not None:
            d["lift_range"] = tuple(float(v) for v in d["lift_range"])
        return cls(**d)

    @property
    def lift_action(self) -> bool:
        """Whether the action has the knee lift (``tg_lift``)."""
        return self.lift_range is not None

    def knee_lift(self, action):
        """The knee lift ``A_k' = (k_lo + k_hi) / 2 + (k_hi - k_lo) / 2 a`` (rad) of the lift
        action ``a`` in [-1, 1], ``[k_lo, k_hi] = lift_range`` (without a lift range: ``A_k``). Affine as A_h' and T' are, but
        without their ``|a|``: a zero action is the middle of the range, and the mean action's
        gradient has a sign there (at the fold of ``|a|`` it has none), where a fine-tune from a
        policy without the action starts (its A_k the middle of the range)."""
        if self.lift_range is None:
            return np.full(np.shape(action), self.knee_amplitude)
        lo, hi = self.lift_range
        return 0.5 * (lo + hi) + 0.5 * (hi - lo) * clip(action, -1.0, 1.0)

    @property
    def lift_ramp(self) -> float:
        """The knee-lift ramp in use (the paper's oscillator has none)."""
        return self.knee_lift_ramp if self.unit else 0.0
