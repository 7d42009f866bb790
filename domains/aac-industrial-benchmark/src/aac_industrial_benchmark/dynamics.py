"""Industrial Benchmark dynamics (Hein et al. 2017, "A benchmark environment motivated by
industrial control problems"), written for this package.

The model follows the published equations and reproduces the reference Python implementation
(``industrial-benchmark-python`` 2.0) step for step: same operations in the same order, and the
same random draws from a ``numpy.random.RandomState`` in the same order, so that a seeded run
matches the reference to rounding (tests/domains/test_industrial_benchmark.py checks whole
episodes).

Scalar float64 arithmetic in plain Python is used for the per-step update: for a single
3-dimensional system it is several times faster than numpy scalars. numpy is used where it helps:
building the Goldstone penalty tables once at import (vectorised over the 13 angles) and for
the random draws.

State (all float64 / int, never float32):

* setpoint ``p``, velocity ``v``, gain ``g``, shift ``h`` (the three steerings, in [0, 100]);
* fatigue ``f`` with its hidden variables ``hv``, ``hg`` (Section 3.3 of the paper);
* consumption ``c``, computed from the last 10 operational costs ``o`` (a delayed convolution)
  plus the Goldstone "mis-calibration" penalty, whose hidden state is ``domain`` (+1/-1),
  ``response`` (+1 advantageous / -1 disadvantageous) and ``phi_idx`` (-6 .. 6).
"""
from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------------------------
# constants (the reference's simTest.properties values)
MAX_REQUIRED_STEP: float = float(np.sin(15.0 / 180.0 * np.pi))
GS_BOUND = 1.5
GS_SETPOINT_DEPENDENCY = 0.02
GS_SCALE = 2.0 * GS_BOUND + 100.0 * GS_SETPOINT_DEPENDENCY  # 5.0: scale of the shift
SHIFT_STEP = ((MAX_REQUIRED_STEP / 0.9) * 100.0) / GS_SCALE  # shift change per unit action
SAFE_ZONE = MAX_REQUIRED_STEP / 2.0
GS_NUMBER_STEPS = 24
GS_MAX_IDX = GS_NUMBER_STEPS // 4  # 6: |phi_idx| of the strongest penalty

CRF = 3.0  # cost weight of fatigue
CRC = 1.0  # cost weight of consumption
CRGS = 25.0  # weight of the Goldstone penalty in consumption

# fatigue
EXP_LAMBDA = 0.1
ACTION_TOLERANCE = 0.05
FATIGUE_AMPLIFICATION = 1.1
FATIGUE_AMPLIFICATION_MAX = 5.0
FATIGUE_AMPLIFICATION_START = 1.2

# operational cost convolution (weights of o[t-9] ... o[t]; oldest first, as stored)
CONV = (0.11111, 0.22222, 0.33333, 0.22222, 0.11111, 0.0, 0.0, 0.0, 0.0, 0.0)
N_OP_COSTS = len(CONV)

MARKOV_STATE_NAMES: tuple[str, ...] = (
    "setpoint", "velocity", "gain", "shift", "fatigue", "consumption",
    *(f"op_cost_t{i}" for i in range(N_OP_COSTS)),
    "ml1", "ml2", "ml3", "hv", "hg",
)
"""Names of the 21 Markov-state variables, in the reference's ``info`` order
(ml1/ml2/ml3: Goldstone domain, system response, phi index)."""

FRAME_NAMES: tuple[str, ...] = ("setpoint", "velocity", "gain", "shift", "fatigue", "consumption")


# --------------------------------------------------------------------------------------------
# Goldstone potential tables: one entry per phi_idx in -6..6, built once (vectorised).
def _goldstone_tables() -> tuple[float, float, float, list[tuple[float, float, float, float, float]]]:
    sqrt, sin = np.sqrt, np.sin
    # normalised, linearly biased Goldstone potential  -a r^2 + b r^4 + k sin(phi) r
    u0 = np.cbrt(1 + sqrt(2)) / sqrt(3)
    r0 = u0 + 1 / (3 * u0)
    lmbd = 2 * r0 ** 2 - r0 ** 4 + 8 * sqrt(2 / 27.0) * r0
    alpha = 2 / lmbd
    beta = 1 / lmbd
    kappa = -8 * sqrt(2 / 27.0) / lmbd
    qh_b = -sqrt(1 / 27.0)

    k = GS_MAX_IDX
    phi = np.mod(np.arange(-k, k + 1) * 2 * np.pi / GS_NUMBER_STEPS, 2 * np.pi)
    sin_phi = sin(phi)
    # radius of the potential's global minimum along each angle
    qh = kappa * np.abs(sin_phi) / (8 * beta)
    signum = np.sign(sin_phi)
    signum[signum == 0] = 1.0
    with np.errstate(invalid="ignore"):
        u = np.cbrt(-signum * qh + sqrt(qh * qh - 1 / 27))
        min_rad_small = u + 1 / (3 * u)
        min_rad_large = signum * sqrt(4 / 3) * np.cos(1 / 3 * np.arccos(-qh * sqrt(27)))
    min_rad = np.where(qh <= qh_b, min_rad_small, min_rad_large)
    # where the optimum is moved to: |sin(phi)|, at least the largest step a policy needs
    opt_rad = np.maximum(np.abs(sin_phi), MAX_REQUIRED_STEP)
    a_opt = np.abs(opt_rad)
    a_min = np.abs(min_rad)
    exponent = (2 - a_opt) / (2 - a_min)
    scaling = (2 - a_min) / (2 - a_opt) ** exponent
    ks = kappa * sin_phi
    rows = [tuple(float(x) for x in row) for row in zip(a_opt, a_min, exponent, scaling, ks)]
    return float(alpha), float(beta), float(kappa), rows


GS_ALPHA, GS_BETA, GS_KAPPA, GS_TABLE = _goldstone_tables()


def goldstone_penalty(phi_idx: int, position: float) -> float:
    """Goldstone potential value (the reference's "reward", negative near the optimum) at the
    effective shift ``position`` for the angle ``phi_idx``."""
    a_opt, a_min, exponent, scaling, ks = GS_TABLE[phi_idx + GS_MAX_IDX]
    ax = abs(position)
    if ax <= a_opt:
        x = position * a_min / a_opt
    else:  # ax > a_opt > 0, so position != 0
        x = math.copysign(a_min + scaling * (ax - a_opt) ** exponent, position)
    rsq = x * x
    return -GS_ALPHA * rsq + GS_BETA * (rsq * rsq) + ks * x


def goldstone_transition(domain: int, response: int, phi_idx: int, position: float
                         ) -> tuple[int, int, int]:
    """One step of the Goldstone hidden state (domain, system response, phi index)."""
    in_safe_zone = abs(position) <= SAFE_ZONE
    if in_safe_zone:
        # domain kept; the angle cools down towards 0
        step = -1 if phi_idx > 0 else (1 if phi_idx < 0 else 0)
    else:
        pos_sign = 1 if position > 0 else -1
        if pos_sign != domain:
            domain = pos_sign
            response = 1
        step = 0 if phi_idx == -domain * GS_MAX_IDX else response * pos_sign
    phi_idx += step
    if abs(phi_idx) >= GS_MAX_IDX:
        response = -1
        # symmetry: fold the angle back into -6 .. 6
        phi_idx = 2 * GS_MAX_IDX - (phi_idx + 4 * GS_MAX_IDX) % (4 * GS_MAX_IDX)
    if phi_idx == 0 and in_safe_zone:
        domain, phi_idx, response = 1, 0, 1
    return domain, response, phi_idx


def _clip(x: float, lo: float, hi: float) -> float:
    # same semantics as np.clip for finite x (max first, then min)
    x = x if x > lo else lo
    return x if x < hi else hi


# --------------------------------------------------------------------------------------------
class IBDynamics:
    """The Industrial Benchmark with a stationary setpoint and its own ``RandomState``.

    ``IBDynamics(setpoint, seed)`` corresponds to the reference ``IDS(setpoint,
    inital_seed=seed)``: it draws the (unused) setpoint-change schedule, then performs the
    initial zero-action step. Afterwards :meth:`draw_next_seed` gives the seed the reference
    ``IBGym`` would use for its next episode.
    """

    __slots__ = ("p", "v", "g", "h", "he", "f", "fb", "c", "cost", "hg", "hv", "ge", "ve",
                 "coc", "oc", "mc", "o", "domain", "response", "phi_idx", "rng",
                 "_ve_min", "_ve_range", "_ge_min", "_ge_range")

    def __init__(self, setpoint: float, seed: int | None = None):
        self.rng = np.random.RandomState(seed)
        p = float(setpoint)
        self.p = p
        # effective-action normalisers depend only on the (stationary) setpoint
        ve_min = ((0 + 1.0 + p) + 1.0) / (100 + 101.0 - p)
        ve_max = ((100 + 1.0 + p) + 1.0) / (0 + 101.0 - p)
        ge_min = 1.0 / (100 + 1.0 + p)
        ge_max = 1.0 / (0 + 1.0 + p)
        self._ve_min, self._ve_range = ve_min, ve_max - ve_min
        self._ge_min, self._ge_range = ge_min, ge_max - ge_min

        self.v = self.g = self.h = 50.0
        self.he = self.f = self.fb = self.c = self.cost = 0.0
        self.hg = self.hv = self.ge = self.ve = 0.0
        self.coc = self.oc = self.mc = 0.0
        self.o: list[float] = [0.0] * N_OP_COSTS
        self.domain, self.response, self.phi_idx = 1, 1, 0

        # The reference draws a schedule for a drifting setpoint even when it is stationary:
        # randint(1, 100) (length), rand (change), rand (10% chance of no change).
        rng = self.rng
        rng.randint(1, 100)
        rng.random_sample()
        rng.random_sample()
        self.step(0.0, 0.0, 0.0, _first=True)

    def draw_next_seed(self) -> int:
        """The reference IBGym's seed for the following episode (one more draw)."""
        return int(self.rng.randint(0, 100000))

    def step(self, dv: float, dg: float, dh: float, _first: bool = False) -> float:
        """Apply deltas (each clipped to [-1, 1]) and advance one step; returns the cost."""
        rng = self.rng
        p = self.p
        # -- actions: bounded changes of velocity, gain and shift
        dv = _clip(dv, -1.0, 1.0)
        dg = _clip(dg, -1.0, 1.0)
        dh = _clip(dh, -1.0, 1.0)
        v = self.v = _clip(self.v + dv, 0.0, 100.0)
        g = self.g = _clip(self.g + 10 * dg, 0.0, 100.0)
        h = self.h = _clip(self.h + SHIFT_STEP * dh, 0.0, 100.0)
        he = self.he = _clip(GS_SCALE * h / 100.0 - GS_SETPOINT_DEPENDENCY * p - GS_BOUND,
                             -GS_BOUND, GS_BOUND)

        # -- fatigue
        ve = self.ve = (((g + 1.0 + p) + 1.0) / (v + 101.0 - p) - self._ve_min) / self._ve_range
        ge = self.ge = (1.0 / (g + 1.0 + p) - self._ge_min) / self._ge_range
        e_g = rng.exponential(EXP_LAMBDA)
        e_v = rng.exponential(EXP_LAMBDA)
        u_g = rng.random_sample()
        u_v = rng.random_sample()
        b_g = float(rng.binomial(1, _clip(ge, 0.001, 0.999)))
        b_v = float(rng.binomial(1, _clip(ve, 0.001, 0.999)))
        n_g = 2.0 * (1.0 / (1.0 + math.exp(-e_g)) - 0.5)
        n_v = 2.0 * (1.0 / (1.0 + math.exp(-e_v)) - 0.5)
        n_g += (1 - n_g) * u_g * b_g * ge
        n_v += (1 - n_v) * u_v * b_v * ve

        hg = self.hg
        if ge <= ACTION_TOLERANCE:
            hg = ge
        elif hg >= FATIGUE_AMPLIFICATION_START:
            hg = min(FATIGUE_AMPLIFICATION_MAX, FATIGUE_AMPLIFICATION * hg)
        else:
            hg = 0.9 * hg + n_g / 3.0
        hv = self.hv
        if ve <= ACTION_TOLERANCE:
            hv = ve
        elif hv >= FATIGUE_AMPLIFICATION_START:
            hv = min(FATIGUE_AMPLIFICATION_MAX, FATIGUE_AMPLIFICATION * hv)
        else:
            hv = 0.9 * hv + n_v / 3.0
        if max(hv, hg) == FATIGUE_AMPLIFICATION_MAX:
            alpha = 1.0 / (1.0 + math.exp(-rng.normal(2.4, 0.4)))
        else:
            alpha = n_v if n_v > n_g else n_g
        fb = 30000.0 / ((5 * v) + 100) - 0.01 * (g * g)
        fb = fb if fb > 0.0 else 0.0
        self.hv, self.hg, self.fb = hv, hg, fb
        f = self.f = (fb * (1 + 2 * alpha)) / 3.0

        # -- operational cost, delayed through a 10-step convolution
        coc = self.coc = math.exp((2.0 * p + 2.5 * g + 4.0 * v) / 100.0)
        o = self.o
        if _first:
            o[:] = [coc] * N_OP_COSTS
        else:
            del o[0]
            o.append(coc)
        oc = self.oc = (o[0] * 0.11111 + o[1] * 0.22222 + o[2] * 0.33333 + o[3] * 0.22222
                        + o[4] * 0.11111)

        # -- Goldstone mis-calibration
        domain, response, phi_idx = goldstone_transition(self.domain, self.response,
                                                         self.phi_idx, he)
        self.domain, self.response, self.phi_idx = domain, response, phi_idx
        mc = self.mc = -goldstone_penalty(phi_idx, he)

        # -- consumption, with heteroscedastic Gaussian noise
        e_hidden = oc - CRGS * (mc - 1.0)
        c = self.c = e_hidden - rng.standard_normal() * (1 + 0.005 * e_hidden)
        cost = self.cost = CRF * f + CRC * c
        return cost

    # -- views ------------------------------------------------------------------------------
    def frame(self) -> list[float]:
        """The observable frame ``[p, v, g, h, f, c]``."""
        return [self.p, self.v, self.g, self.h, self.f, self.c]

    def markov_state(self) -> list[float]:
        """The 21 Markov-state values in :data:`MARKOV_STATE_NAMES` order."""
        return [self.p, self.v, self.g, self.h, self.f, self.c, *self.o,
                float(self.domain), float(self.response), float(self.phi_idx), self.hv, self.hg]
