"""Numpy inference of a GRU weights file: the estimator, tick by tick or per window, and decoders.

Gates follow torch.nn.GRU (order r, z, n):
    r = σ(W_ir x + b_ir + W_hr h + b_hr),  z = σ(W_iz x + b_iz + W_hz h + b_hz),
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h.
One network gives both legs: the right leg's input is the left/right-mirrored kinematics
(`MIRROR`), folded into one product for both legs (`_fused_weights`); the hidden state is kept as
(h + 1) / 2 so that every non-linearity is a logistic function (`_Columns`).

Streaming versus windowed. Training runs the GRU over each window of `window` samples from
h = 0 and reads the last hidden state. A controller has two ways to follow that:
- "exact": `window` hidden states per leg, started one tick apart; each tick steps them
  all with the new sample, outputs the one that has now seen exactly `window` samples and restarts
  it from h = 0. The output equals the windowed model at every tick (to float rounding); cost
  O(window) per tick, but as one matrix product (a column per slot, both legs in each).
- "streaming" (the GMF controller's default): one hidden state per leg carried forever, O(1)
  per tick. Identical to the windowed
  model for the first `window` ticks (both start from h = 0), then it differs by how much the
  GRU still remembers of what came before the window: it is the model run on an ever longer
  window, which training never saw.
Before the first `window` ticks both modes give the GRU over all samples so far, from h = 0.
How far "streaming" strays is a property of the trained weights (how fast the GRU forgets);
`streaming_deviation` measures it on a recording. Two GRUs trained on synthetic gait
(test_training.synthetic_recordings, 8 subjects, 80 epochs of 8192 windows) forget within about
0.5 s: the output over the last 50 samples differs from that over the whole history by 3e-10
(gmf) and 3e-4 (gmf_invertible), over the last 100 by 5e-17 and 5e-8; max |streaming − exact|
of M_hat was 4e-15 and 7e-7 Nm/kg, both on held-out synthetic subjects and on OpenSim subject01's
real hip angles resampled to 100 Hz. Cost per tick (numpy, this shared 2-core machine, best of
runs; `exosim bench --only controller estimation`): streaming 4.5 µs, exact 81 µs; a whole
`GMFController.step` about 10 µs (streaming) and 87 µs (exact), with gmf and gmf_invertible
weights alike (the decoder runs as linear pieces): the budget at 100 Hz is 10 ms.
For the shipped weights (assets/weights/gmf_gru.safetensors) tests/test_controllers.py checks that
the streaming GMF controller's estimate stays within 1e-4 Nm/kg of the exact one over a simulated
walk; check new weights the same way (`streaming_deviation`) or use "exact".
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy import add, multiply, subtract
from scipy.special import expit

from controllers.weights import CHANNELS, MIRROR, Weights

MODES = ("exact", "streaming")
N_INPUTS = len(CHANNELS)
"""Estimator inputs per leg."""


def _leaky_relu(x: np.ndarray, slope: float) -> np.ndarray:
    return np.where(x > 0, x, slope * x)


def _linear_stack(tensors: dict[str, np.ndarray], prefix: str) -> list[tuple[np.ndarray,
                                                                               np.ndarray]]:
    """(W^T, b) of the Linear layers `prefix`.0, .2, .4, ... (an nn.Sequential with activations
    between)."""
    layers = []
    while f"{prefix}.{2 * len(layers)}.weight" in tensors:
        i = 2 * len(layers)
        layers.append((tensors[f"{prefix}.{i}.weight"].T.astype(np.float64),
                       tensors[f"{prefix}.{i}.bias"].astype(np.float64)))
    return layers


def _mlp(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray, slope: float) -> np.ndarray:
    """LeakyReLU between the layers, none after the last; x (n, in) -> (n, out)."""
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = _leaky_relu(x, slope)
    return x


def _fused_weights(weights: Weights, legs: tuple[np.ndarray, ...]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The GRU of L legs as one product on the column [x; g_1 .. g_L; 1], leg l reading
    x[legs[l]] of the raw inputs x (the input normalisation folded in), with each hidden state
    kept as g = (h + 1) / 2 (`_Columns`): W (4·L·H, 6 + L·H + 1) with
    W [x; g; 1] = [a_r; a_z; 2 a_nx; 2 a_nh] (blocks of L·H rows, leg by leg), where a_r, a_z
    are the r and z gates' pre-activations, a_nx = W_in x + b_in and a_nh = W_hn h + b_hn. And
    the head V (L, L·H + 1) with V [g; 1] = the legs' outputs."""
    t = {k: v.astype(np.float64) for k, v in weights.tensors.items()}
    w_ih = t["estimator.body.gru.weight_ih_l0"]  # (3H, 6), gates r, z, n
    w_hh = t["estimator.body.gru.weight_hh_l0"]  # (3H, H)
    b_ih, b_hh = t["estimator.body.gru.bias_ih_l0"], t["estimator.body.gru.bias_hh_l0"]
    w_x = w_ih / weights.x_sd  # W_ih (x - mean) / sd = w_x x + b_x
    b_x = b_ih - w_ih @ (weights.x_mean / weights.x_sd)
    w_g, b_g = 2.0 * w_hh, b_hh - w_hh.sum(axis=1)  # W_hh h + b_hh = w_g g + b_g
    w_head, b_head = t["estimator.head.weight"][0], t["estimator.head.bias"][0]
    n, n_legs = w_hh.shape[1], len(legs)
    # Per gate block: (input weights, state weights, bias), each with the gate's H rows.
    blocks = [(w_x[:n], w_g[:n], b_x[:n] + b_g[:n]),
              (w_x[n:2 * n], w_g[n:2 * n], b_x[n:2 * n] + b_g[n:2 * n]),
              (2.0 * w_x[2 * n:], np.zeros((n, n)), 2.0 * b_x[2 * n:]),
              (np.zeros((n, N_INPUTS)), 2.0 * w_g[2 * n:], 2.0 * b_g[2 * n:])]
    fused = np.zeros((4 * n_legs * n, N_INPUTS + n_legs * n + 1))
    head = np.zeros((n_legs, n_legs * n + 1))
    for leg, channels in enumerate(legs):
        state = slice(leg * n, (leg + 1) * n)  # the leg's g in [g_1 .. g_L]
        for block, (w_in, w_state, bias) in enumerate(blocks):
            rows = slice((block * n_legs + leg) * n, (block * n_legs + leg + 1) * n)
            fused[rows, channels] = w_in  # x[channels] is the leg's input
            fused[rows, N_INPUTS + state.start:N_INPUTS + state.stop] = w_state
            fused[rows, -1] = bias
        head[leg, state], head[leg, -1] = 2.0 * w_head, b_head - w_head.sum()
    return fused, head


class _Columns:
    """Columns [x; g; 1] (6 + n + 1, slots) that the fused product `fused` (4n, 6 + n + 1)
    reads (n = legs · H), the gates (4n, slots) it writes, and views of their blocks (row blocks:
    contiguous); one GRU step updates g in place. A step is the product and seven element-wise
    calls on these preallocated views: numpy's overhead per call (about 0.4 µs here, more than
    the arithmetic on 32 values) is most of its cost, so the views are bound once and the
    calls pass their output positionally.

    The hidden state is kept as g = (h + 1) / 2 (h = 0 is g = 1/2; `_fused_weights` folds the
    change into the weights) so that the GRU's tanh becomes a logistic function like its two
    gates, tanh(p) = 2σ(2p) − 1, and its update keeps its form: with s = σ(2p) = (n + 1) / 2,
    h' = n + z ⊙ (h − n) is g' = s + z ⊙ (g − s). Why no tanh: on this machine's AVX-512 CPU,
    numpy's tanh loop (like OpenBLAS's kernels for a row vector times a matrix) puts the core in
    a lower-frequency licence for about a millisecond after, which slowed the closed loop's next
    ten MuJoCo steps by about 8 µs per tick; scipy's `expit` and a matrix times a column vector
    do not (bench/closed_loop.py measures the loop).
    """

    def __init__(self, fused: np.ndarray, slots: int) -> None:
        n = fused.shape[0] // 4
        self._fused = fused
        self.columns = np.zeros((N_INPUTS + n + 1, slots))
        self.columns[-1] = 1.0
        self.x, self.g = self.columns[:N_INPUTS], self.columns[N_INPUTS:-1]
        self.g_one = self.columns[N_INPUTS:]  # [g; 1]: the head reads it
        self.g[:] = 0.5
        self.gates = np.empty((4 * n, slots))
        gates = self.gates
        # r and z together, r, z, 2 a_nx, 2 a_nh (becomes s), g
        self._views = (gates[:2 * n], gates[:n], gates[n:2 * n], gates[2 * n:3 * n],
                       gates[3 * n:], self.g)

    def step(self) -> None:
        """g <- s + z ⊙ (g − s), from the gates of the current columns (`_fused_weights`)."""
        r_z, r, z, n_x, s, g = self._views
        self._fused.dot(self.columns, self.gates)  # the method: no array-function dispatch
        expit(r_z, r_z)
        multiply(s, r, s)  # r ⊙ 2 a_nh
        add(s, n_x, s)  # 2p
        expit(s, s)  # s = σ(2p) = (n + 1) / 2
        subtract(g, s, g)
        multiply(g, z, g)
        add(g, s, g)


class GRUEstimator:
    """E(X) of a GRU weights file: raw kinematics in, the estimator's output (GMF, or M for b1).

    Args:
        weights: a GRU weights file.
        mode: "exact" or "streaming" (see the module docstring).

    A tick is one matrix product for every hidden state (both legs, all slots: the right leg's
    mirroring and the input normalisation live in the weights) and a few in-place element-wise
    operations on preallocated columns (`_Columns`), one column per slot.
    """

    def __init__(self, weights: Weights, mode: str = "exact") -> None:
        if weights.estimator != "gru":
            raise ValueError(f"GRUEstimator needs a GRU estimator, the weights hold "
                             f"{weights.estimator!r}")
        if weights.method == "b2":
            raise ValueError("b2 (fusion) feeds q into its head; numpy inference covers b1, "
                             "gmf and gmf_invertible")
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {MODES}")
        self.mode = mode
        self._restarts = mode == "exact"
        self.window = weights.window
        self.hidden = weights.tensors["estimator.body.gru.weight_hh_l0"].shape[1]
        self._one_leg = _fused_weights(weights, (np.arange(N_INPUTS),))
        fused, self._head = _fused_weights(weights, (np.arange(N_INPUTS), MIRROR))
        slots = self.window if mode == "exact" else 1
        self._state = _Columns(fused, slots)
        # Where a tick's 6 inputs go: the one column's x, or every slot's (a broadcast).
        self._inputs = self._state.x[:, 0] if slots == 1 else self._state.x.T
        self._slots = [self._state.g_one[:, slot] for slot in range(slots)]  # [g; 1] each
        self._out = np.empty(len(self._head))
        self.reset()

    def reset(self) -> None:
        """Back to h = 0 (every slot)."""
        self._state.g[:] = 0.5
        self._tick = 0  # the slot that outputs next

    def _advance(self, kinematics: np.ndarray | Sequence[float]) -> np.ndarray:
        """Steps every slot with this tick's raw kinematics (6); [g; 1] of the slot that
        outputs now."""
        if self._restarts:  # last tick's output slot has seen `window` samples: h = 0 again
            self._slots[self._tick - 1][:-1] = 0.5
        self._inputs[:] = kinematics
        self._state.step()
        slot = self._slots[self._tick]
        self._tick = (self._tick + 1) % len(self._slots)
        return slot

    def tick(self, kinematics: np.ndarray | Sequence[float]) -> np.ndarray:
        """Output (left, right) after this tick's raw kinematics (6), `CHANNELS` order."""
        return self._head.dot(self._advance(kinematics))

    def tick_floats(self, kinematics: np.ndarray | Sequence[float]) -> list[float]:
        """`tick` as two Python floats, for the control loop."""
        return self._head.dot(self._advance(kinematics), self._out).tolist()

    def windowed(self, x: np.ndarray) -> np.ndarray:
        """Output (batch,) for raw windows x (batch, time, 6), each from h = 0, as in training."""
        fused, head = self._one_leg
        state = _Columns(fused, len(x))
        for t in range(x.shape[1]):
            state.x[:] = x[:, t].T
            state.step()
        return (head @ state.g_one)[0]


def streaming_deviation(weights: Weights, kinematics: np.ndarray) -> float:
    """max |streaming − exact| estimator output over raw `kinematics` (T, 6), both legs, in the
    output's unit (GMF or Nm/kg for b1); zero over the first `window` ticks by construction."""
    exact, streaming = GRUEstimator(weights, "exact"), GRUEstimator(weights, "streaming")
    return max((float(np.abs(exact.tick(k) - streaming.tick(k)).max()) for k in kinematics),
               default=0.0)


@dataclass(frozen=True)
class PiecewiseLinear:
    """y = slopes[i] · x + intercepts[i] on piece i; the pieces meet at the increasing `breaks`
    (piece 0 below breaks[0], the last above breaks[-1])."""

    breaks: tuple[float, ...]
    slopes: tuple[float, ...]
    intercepts: tuple[float, ...]

    def __call__(self, x: float) -> float:
        i = bisect_right(self.breaks, x)
        return self.slopes[i] * x + self.intercepts[i]

    def pair(self, left: float, right: float) -> tuple[float, float]:
        """(self(left), self(right)) in one call, for the control loop's two legs."""
        breaks, slopes, intercepts = self.breaks, self.slopes, self.intercepts
        i, j = bisect_right(breaks, left), bisect_right(breaks, right)
        return slopes[i] * left + intercepts[i], slopes[j] * right + intercepts[j]


_Affine = tuple[np.ndarray, np.ndarray]
"""(A (m, k), c (k,)): v -> v A + c."""


def _inside(low: float, high: float) -> float:
    """A point strictly inside (low, high); either end may be infinite."""
    if math.isinf(low) and math.isinf(high):
        return 0.0
    if math.isinf(low):
        return high - 1.0
    return low + 1.0 if math.isinf(high) else 0.5 * (low + high)


def piecewise_linear(chain: list[_Affine | np.ndarray]) -> PiecewiseLinear:
    """The pieces of x -> chain(x) for a scalar x, where `chain` applies affine maps (A, c) and
    leaky rectifiers (an array of negative-side slopes s: v -> v if v >= 0 else s v) in turn and
    ends with one output. Exact: on each piece every rectifier input keeps its sign, so the map
    is affine there; the breaks are the rectifier inputs' zero crossings, found layer by layer.
    """
    pieces = [(-math.inf, math.inf, np.ones(1), np.zeros(1))]  # (low, high, alpha, beta)
    for op in chain:
        if isinstance(op, tuple):
            a, c = op
            pieces = [(low, high, alpha @ a, beta @ a + c) for low, high, alpha, beta in pieces]
            continue
        split = []
        for low, high, alpha, beta in pieces:  # the values are alpha x + beta on (low, high)
            with np.errstate(divide="ignore", invalid="ignore"):
                roots = -beta / alpha
            edges = [low, *np.unique(roots[(roots > low) & (roots < high)]).tolist(), high]
            for left, right in pairwise(edges):
                factor = np.where(alpha * _inside(left, right) + beta >= 0, 1.0, op)
                split.append((left, right, factor * alpha, factor * beta))
        pieces = split
    if pieces[0][2].shape != (1,):
        raise ValueError(f"the chain ends with {pieces[0][2].shape[0]} outputs, not 1")
    return PiecewiseLinear(breaks=tuple(low for low, *_ in pieces[1:]),
                           slopes=tuple(float(alpha[0]) for *_, alpha, _ in pieces),
                           intercepts=tuple(float(beta[0]) for *_, beta in pieces))


class Decoder:
    """M = D(estimator output, q) of a weights file: identity (b1), the decoder MLP (gmf) or the
    exact inverse of the conditional monotone flow (gmf_invertible); LeakyReLU slope from the
    header (torch's 0.01).

    For one wearer q is fixed and every decoder is a continuous piecewise-linear function of the
    scalar estimator output (LeakyReLU layers, the flow's leaky stages): `for_body` finds its
    pieces once, and the control loop evaluates one piece per leg (a bisection and a
    multiply-add) instead of the network.
    """

    def __init__(self, weights: Weights) -> None:
        if weights.method not in ("b1", "gmf", "gmf_invertible"):
            raise ValueError(f"no numpy decoder for method {weights.method!r}")
        self.method = weights.method
        self._q_mean, self._q_sd = weights.q_mean, weights.q_sd
        if self.method != "b1":
            self._slope = weights.architecture["leaky_relu_slope"]
        if self.method == "gmf":
            self._layers = _linear_stack(weights.tensors, "decoder.layers")
        elif self.method == "gmf_invertible":
            self._layers = _linear_stack(weights.tensors, "flow.conditioner")
            self._n_stages = weights.architecture["flow"]["layers"]
            self._max_log_slope = weights.architecture["flow"]["max_log_slope"]
            self._max_offset = weights.architecture["flow"]["max_offset"]

    def _stages(self, q_n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flow slopes a (n, K+1), offsets b (n, K+1), leaky slopes c (n, K) at normalised q."""
        raw = _mlp(self._layers, q_n, self._slope)  # (n, 3K + 2)
        k, s, b = self._n_stages + 1, self._max_log_slope, self._max_offset
        return (np.exp(s * np.tanh(raw[:, :k] / s)), b * np.tanh(raw[:, k:2 * k] / b),
                np.exp(s * np.tanh(raw[:, 2 * k:] / s)))

    def _flow(self, y: np.ndarray, q_n: np.ndarray) -> np.ndarray:
        a, b, c = self._stages(q_n)
        for k in range(self._n_stages):
            y = a[:, k] * y + b[:, k]
            y = np.where(y >= 0, y, c[:, k] * y)
        return a[:, -1] * y + b[:, -1]

    def _flow_inverse(self, y: np.ndarray, q_n: np.ndarray) -> np.ndarray:
        a, b, c = self._stages(q_n)
        y = (y - b[:, -1]) / a[:, -1]
        for k in reversed(range(self._n_stages)):
            y = np.where(y >= 0, y, y / c[:, k])
            y = (y - b[:, k]) / a[:, k]
        return y

    def _chain(self, q_n: np.ndarray) -> list[_Affine | np.ndarray]:
        """`decode` at normalised q (2,) as a `piecewise_linear` chain on the scalar value."""
        if self.method == "b1":
            return []
        if self.method == "gmf":
            (first, bias), *rest = self._layers
            chain = [(first[:1], q_n @ first[1:] + bias)]
            for w, b in rest:
                chain += [np.full(len(chain[-1][1]), self._slope), (w, b)]
            return chain
        forward, inverse = (self._stages(np.zeros((1, 2))), self._stages(q_n[None]))
        a, b, c = (stage[0] for stage in forward)
        chain = []
        for k in range(self._n_stages):
            chain += [(a[k:k + 1, None], b[k:k + 1]), c[k:k + 1]]
        chain.append((a[-1:, None], b[-1:]))
        a, b, c = (stage[0] for stage in inverse)
        chain.append((1.0 / a[-1:, None], -b[-1:] / a[-1:]))
        for k in reversed(range(self._n_stages)):
            chain += [1.0 / c[k:k + 1], (1.0 / a[k:k + 1, None], -b[k:k + 1] / a[k:k + 1])]
        return chain

    def for_body(self, q: np.ndarray) -> PiecewiseLinear:
        """M = D(value, q), Nm/kg, for one wearer's raw q = [mass kg, height m], as exact
        pieces."""
        q_n = (np.asarray(q, float) - self._q_mean) / self._q_sd
        return piecewise_linear(self._chain(q_n))

    def decode(self, value: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Moment (n,), Nm/kg, of estimator outputs (n,) and raw q = [mass kg, height m],
        (n, 2) or (2,) for all."""
        value = np.asarray(value, dtype=np.float64)
        if self.method == "b1":
            return value
        q_n = np.broadcast_to((np.asarray(q, float) - self._q_mean) / self._q_sd,
                              (len(value), 2))
        if self.method == "gmf":
            return _mlp(self._layers, np.column_stack([value, q_n]), self._slope)[:, 0]
        return self._flow_inverse(self._flow(value, np.zeros_like(q_n)), q_n)
