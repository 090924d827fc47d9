"""Numpy inference of a GRU weights file: the estimator, tick by tick or per window, and decoders.

Gates follow torch.nn.GRU (order r, z, n):
    r = σ(W_ir x + b_ir + W_hr h + b_hr),  z = σ(W_iz x + b_iz + W_hz h + b_hz),
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h.
One network gives both legs: the right leg's input is the left/right-mirrored kinematics
(`MIRROR`), so the two legs run as a batch of two.

Streaming versus windowed. Training runs the GRU over each window of `window` samples from
h = 0 and reads the last hidden state. A controller has two ways to follow that:
- "exact" (default): `window` hidden states per leg, started one tick apart; each tick steps them
  all with the new sample, outputs the one that has now seen exactly `window` samples and restarts
  it from h = 0. The output equals the windowed model at every tick (to float rounding); cost
  O(window) per tick, but as one batched matrix product (2·window rows).
- "streaming": one hidden state per leg carried forever, O(1) per tick. Identical to the windowed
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
real hip angles resampled to 100 Hz. Cost per tick (numpy, this 2-core machine): exact 95 µs,
streaming 21 µs; a whole `GMFController.step` (median) 160 µs and 90 µs with gmf weights, 215 µs
and 125 µs with gmf_invertible ones (its decoder runs the conditioner twice): the budget at
100 Hz is 10 ms.
"exact" stays the default: it needs no such check for new weights.
"""

from __future__ import annotations

import numpy as np

from controllers.weights import MIRROR, Weights

MODES = ("exact", "streaming")


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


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


class GRUEstimator:
    """E(X) of a GRU weights file: raw kinematics in, the estimator's output (GMF, or M for b1).

    Args:
        weights: a GRU weights file.
        mode: "exact" or "streaming" (see the module docstring).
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
        t = {k: v.astype(np.float64) for k, v in weights.tensors.items()}
        self.mode = mode
        self.window = weights.window
        self.hidden = t["estimator.body.gru.weight_hh_l0"].shape[1]
        self._w_ih = t["estimator.body.gru.weight_ih_l0"].T  # (6, 3H)
        self._w_hh = t["estimator.body.gru.weight_hh_l0"].T  # (H, 3H)
        self._b_ih = t["estimator.body.gru.bias_ih_l0"]  # (3H,)
        self._b_hh = t["estimator.body.gru.bias_hh_l0"]  # (3H,)
        self._w_out = t["estimator.head.weight"][0]  # (H,)
        self._b_out = float(t["estimator.head.bias"][0])
        self._x_mean, self._x_sd = weights.x_mean, weights.x_sd
        self.reset()

    def reset(self) -> None:
        """Back to h = 0 (every slot)."""
        slots = self.window if self.mode == "exact" else 1
        self._h = np.zeros((slots, 2, self.hidden))  # (slot, leg, H)
        self._tick = 0

    def _step(self, h: np.ndarray, gates_x: np.ndarray) -> np.ndarray:
        """One GRU step; h (..., H), gates_x = W_ih x + b_ih (..., 3H), broadcast together."""
        n = self.hidden
        gates_h = h @ self._w_hh + self._b_hh  # (..., 3H)
        r = _sigmoid(gates_x[..., :n] + gates_h[..., :n])
        z = _sigmoid(gates_x[..., n:2 * n] + gates_h[..., n:2 * n])
        candidate = np.tanh(gates_x[..., 2 * n:] + r * gates_h[..., 2 * n:])
        return (1.0 - z) * candidate + z * h

    def _normalise(self, x: np.ndarray) -> np.ndarray:
        return (x - self._x_mean) / self._x_sd

    def tick(self, kinematics: np.ndarray) -> np.ndarray:
        """Output (left, right) after this tick's raw kinematics (6,), `CHANNELS` order."""
        legs = self._normalise(np.stack([kinematics, kinematics[MIRROR]]))  # (2, 6)
        self._h = self._step(self._h, legs @ self._w_ih + self._b_ih)  # (slot, 2, H)
        slot = self._tick % len(self._h)
        out = self._h[slot] @ self._w_out + self._b_out  # (2,)
        if self.mode == "exact":
            self._h[slot] = 0.0  # restarts: has seen `window` samples at tick + window
        self._tick += 1
        return out

    def windowed(self, x: np.ndarray) -> np.ndarray:
        """Output (batch,) for raw windows x (batch, time, 6), each from h = 0, as in training."""
        gates_x = self._normalise(x) @ self._w_ih + self._b_ih  # (batch, time, 3H)
        h = np.zeros((len(x), self.hidden))
        for t in range(x.shape[1]):
            h = self._step(h, gates_x[:, t])
        return h @ self._w_out + self._b_out


def streaming_deviation(weights: Weights, kinematics: np.ndarray) -> float:
    """max |streaming − exact| estimator output over raw `kinematics` (T, 6), both legs, in the
    output's unit (GMF or Nm/kg for b1); zero over the first `window` ticks by construction."""
    exact, streaming = GRUEstimator(weights, "exact"), GRUEstimator(weights, "streaming")
    return max((float(np.abs(exact.tick(k) - streaming.tick(k)).max()) for k in kinematics),
               default=0.0)


class Decoder:
    """M = D(estimator output, q) of a weights file: identity (b1), the decoder MLP (gmf) or the
    exact inverse of the conditional monotone flow (gmf_invertible); LeakyReLU slope from the
    header (torch's 0.01)."""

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
