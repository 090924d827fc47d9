"""The networks of the GMF method and its baselines (shared/method.md), in torch.

Estimators map a window X (batch, time, 6) to one scalar per window and never see the body
parameters q. Each is a body (window -> features) and a linear head:

| kind | body | features |
|---|---|---|
| gru | GRU(6 -> 16, one layer), hidden state of the last step (from h = 0 each window) | 16 |
| fcnn | flatten (time·6) -> 32 -> 16 -> 16, ReLU after each | 16 |
| cnn | conv 6->32->64->32, kernel 3, padding 1, ReLU after each; average over time | 32 |
| tcn | 2 residual blocks of two 32-channel convs, kernel 3 (dilation 1 pad 1; 2 pad 2) | 32 |

Readings of method.md where it is terse:
- FCNN "3 fully connected layers: 32, then two hidden layers of 16": three hidden layers of
  widths 32, 16, 16; the output is the same 16 x 1 linear head as the GRU's.
- CNN and TCN activation: ReLU (unspecified in the study).
- TCN: the paddings given, 1 at dilation 1 and 2 at dilation 2, are (kernel - 1)·dilation / 2,
  i.e. symmetric "same" padding, so the TCN is not causal inside the window. That leaks nothing:
  the window ends at the estimated sample t. A block is conv -> ReLU -> conv, plus the input (a
  1x1 conv when the channel count changes, 6 -> 32 in block 1), then ReLU. Because the last
  step of a same-padded stack sees zero padding on its right, the output averages over time
  (as the CNN) before the 32 x 1 head.

Methods (`METHODS`):
- b1: M_hat = E(X).
- b2: conventional fusion: estimator body on X, q -> 16 (ReLU); concatenated -> 16 (ReLU) -> 1.
- gmf: generator G(q, M) and decoder D(GMF, q), each 5 hidden layers of 32 with LeakyReLU
  (slope 0.01) after each and a linear scalar output; M_hat = D(E(X), q).
- gmf_invertible (beyond the study): GMF = f_0^-1(f_q(M)), f_q a monotone piecewise-linear flow
  whose parameters come from q (`ConditionalMonotoneFlow`); the decoder is its exact inverse.

Parameters (E = estimator; G, D = 4385 each; flow 1515, fewer than G + D = 8770):

| estimator | E, b1 | b2 | gmf (E + G + D) | gmf_invertible (E + flow) |
|---|---|---|---|---|
| gru | 1169 | 1745 | 9939 | 2684 |
| fcnn | 20049 | 20625 | 28819 | 21564 |
| cnn | 13025 | 13841 | 21795 | 14540 |
| tcn | 10177 | 10993 | 18947 | 11692 |

All models take raw X and q and normalise them with the training statistics they hold as
buffers (`Normaliser`); q enters every q-aware network normalised, M in Nm/kg. G and D keep
torch's default initialisation: it starts G nearly constant (SD(GMF)/SD(M) about 0.01), and on
synthetic data the joint loss stays on that plateau for about 400 steps before G becomes
decodable; a Kaiming initialisation escapes at once but settles on a q-dominated GMF that the
estimator cannot predict (validation RMSE 0.22 vs 0.04 Nm/kg after 60 short epochs).
"""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from controllers.weights import CHANNELS
from training.windows import NormStats

ESTIMATORS = ("gru", "fcnn", "cnn", "tcn")
METHODS = ("b1", "b2", "gmf", "gmf_invertible")
N_CHANNELS = len(CHANNELS)
LEAKY_SLOPE = 0.01
"""LeakyReLU negative slope of G and D (torch's default)."""
ESTIMATOR_SIZES: dict[str, dict[str, Any]] = {
    "gru": {"hidden": 16},
    "fcnn": {"hidden": [32, 16, 16]},
    "cnn": {"channels": [32, 64, 32], "kernel": 3},
    "tcn": {"channels": 32, "kernel": 3, "dilations": [1, 2]},
}
GMF_HIDDEN = [32] * 5
FUSION = {"q_hidden": 16, "head_hidden": 16}
FLOW = {"layers": 3, "conditioner_hidden": [32, 32], "max_log_slope": 1.0, "max_offset": 3.0}
"""gmf_invertible: 3 affine + leaky stages and a final affine; each log slope is squashed into
(-1, 1) (slopes 0.37 to 2.7 per stage), each offset into (-3, 3) Nm/kg."""


def linear_stack(sizes: list[int], activation: type[nn.Module], last: bool) -> nn.Sequential:
    """Linear layers sizes[0] -> ... -> sizes[-1], an activation after each but, unless `last`,
    the final one (layers at indices 0, 2, 4, ...)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if last or i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


class Normaliser(nn.Module):
    """Training-set standardisation of X channels and of q, as buffers."""

    def __init__(self, norm: NormStats) -> None:
        super().__init__()
        for name in ("x_mean", "x_sd", "q_mean", "q_sd"):
            self.register_buffer(name, torch.as_tensor(getattr(norm, name), dtype=torch.float32))

    def x(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.x_mean) / self.x_sd  # (batch, time, 6)

    def q(self, q: torch.Tensor) -> torch.Tensor:
        return (q - self.q_mean) / self.q_sd  # (batch, 2)


class GRUBody(nn.Module):
    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.gru = nn.GRU(N_CHANNELS, hidden, batch_first=True)
        self.features = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.gru(x)  # (batch, time, hidden), from h = 0
        return out[:, -1]  # (batch, hidden)


class FCNNBody(nn.Module):
    def __init__(self, hidden: list[int], window: int) -> None:
        super().__init__()
        self.layers = linear_stack([window * N_CHANNELS, *hidden], nn.ReLU, last=True)
        self.features = hidden[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x.flatten(1))  # (batch, time·6) -> (batch, 16)


class CNNBody(nn.Module):
    def __init__(self, channels: list[int], kernel: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for n_in, n_out in zip([N_CHANNELS, *channels[:-1]], channels, strict=True):
            layers += [nn.Conv1d(n_in, n_out, kernel, padding=kernel // 2), nn.ReLU()]
        self.layers = nn.Sequential(*layers)
        self.features = channels[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x.transpose(1, 2)).mean(-1)  # (batch, 6, time) -> (batch, 32)


class ResidualBlock(nn.Module):
    """conv -> ReLU -> conv (same padding, `dilation`), plus the (1x1-projected) input, ReLU."""

    def __init__(self, n_in: int, width: int, kernel: int, dilation: int) -> None:
        super().__init__()
        padding = (kernel - 1) * dilation // 2
        self.conv1 = nn.Conv1d(n_in, width, kernel, padding=padding, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, kernel, padding=padding, dilation=dilation)
        self.skip = nn.Conv1d(n_in, width, 1) if n_in != width else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.conv2(F.relu(self.conv1(x))) + self.skip(x))  # (batch, 32, time)


class TCNBody(nn.Module):
    def __init__(self, channels: int, kernel: int, dilations: list[int]) -> None:
        super().__init__()
        inputs = [N_CHANNELS] + [channels] * (len(dilations) - 1)
        self.blocks = nn.Sequential(*(ResidualBlock(n_in, channels, kernel, d)
                                      for n_in, d in zip(inputs, dilations, strict=True)))
        self.features = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(x.transpose(1, 2)).mean(-1)  # (batch, 6, time) -> (batch, 32)


def estimator_body(kind: str, window: int) -> GRUBody | FCNNBody | CNNBody | TCNBody:
    """The body of estimator `kind` for windows of `window` samples."""
    sizes = ESTIMATOR_SIZES[kind]
    if kind == "gru":
        return GRUBody(sizes["hidden"])
    if kind == "fcnn":
        return FCNNBody(sizes["hidden"], window)
    if kind == "cnn":
        return CNNBody(sizes["channels"], sizes["kernel"])
    return TCNBody(sizes["channels"], sizes["kernel"], sizes["dilations"])


class Estimator(nn.Module):
    """E(X): body + linear head; sees the (normalised) window only, never q."""

    def __init__(self, kind: str, window: int) -> None:
        super().__init__()
        self.body = estimator_body(kind, window)
        self.head = nn.Linear(self.body.features, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x)).squeeze(-1)  # (batch, time, 6) -> (batch,)


class ConditionedMLP(nn.Module):
    """G(q, M) or D(GMF, q): [scalar, q] -> 5 x 32 LeakyReLU -> scalar."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = linear_stack([3, *GMF_HIDDEN, 1], nn.LeakyReLU, last=False)

    def forward(self, value: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        return self.layers(torch.cat([value[:, None], q], 1)).squeeze(-1)  # (batch,)


class ConditionalMonotoneFlow(nn.Module):
    """A strictly increasing map of the moment whose shape depends on q, exactly invertible.

    f_q = A_K ∘ L_{K-1} ∘ A_{K-1} ∘ ... ∘ L_0 ∘ A_0 with affine stages A_k(y) = a_k y + b_k and
    leaky stages L_k(y) = y for y >= 0, c_k y otherwise. A conditioner MLP of q (2 -> 32 -> 32
    -> 3K + 2, LeakyReLU) gives a_k, c_k = exp(s) with s squashed into (-S, S) and b_k squashed
    into (-B, B) Nm/kg (`FLOW`), so the map stays well conditioned. The result is a continuous
    piecewise-linear function with K q-dependent kinks (e.g. flexion and extension moments
    scaled differently per body), and each stage inverts in closed form. The flow runs in
    float64 and returns its input's dtype: in float64 decoding reproduces M to ~1e-15 whatever
    the parameters; a float32 GMF carries its own rounding (~1e-7 relative) into M, amplified
    by the local slope dM/dGMF.

    The GMF is pinned to the reference body q = 0 (the training mean): GMF = f_0^-1(f_q(M)), so
    for the mean body GMF = M. Without the pin, shrinking every slope would make L1 vanish with
    no loss of invertibility (the feature would collapse in scale).
    """

    def __init__(self) -> None:
        super().__init__()
        self.n_layers = FLOW["layers"]
        self.max_log_slope = FLOW["max_log_slope"]
        self.max_offset = FLOW["max_offset"]
        self.conditioner = linear_stack([2, *FLOW["conditioner_hidden"], 3 * self.n_layers + 2],
                                        nn.LeakyReLU, last=False)
        nn.init.zeros_(self.conditioner[-1].weight)  # start at the identity map
        nn.init.zeros_(self.conditioner[-1].bias)

    def _stages(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Slopes a (batch, K+1), offsets b (batch, K+1), leaky slopes c (batch, K), float64."""
        raw = self.conditioner(q).double()  # (batch, 3K + 2)
        k, s, b = self.n_layers + 1, self.max_log_slope, self.max_offset
        return ((s * torch.tanh(raw[:, :k] / s)).exp(), b * torch.tanh(raw[:, k:2 * k] / b),
                (s * torch.tanh(raw[:, 2 * k:] / s)).exp())

    def _forward(self, m: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        a, b, c = self._stages(q)
        y = m  # (batch,)
        for k in range(self.n_layers):
            y = a[:, k] * y + b[:, k]
            y = torch.where(y >= 0, y, c[:, k] * y)
        return a[:, -1] * y + b[:, -1]

    def _inverse(self, y: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        a, b, c = self._stages(q)
        y = (y - b[:, -1]) / a[:, -1]
        for k in reversed(range(self.n_layers)):
            y = torch.where(y >= 0, y, y / c[:, k])
            y = (y - b[:, k]) / a[:, k]
        return y

    def generate(self, m: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """GMF (batch,) of moments m (batch,) for normalised q (batch, 2)."""
        return self._inverse(self._forward(m.double(), q), torch.zeros_like(q)).to(m.dtype)

    def decode(self, gmf: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Moment (batch,) of GMF (batch,), the exact inverse of `generate`."""
        return self._inverse(self._forward(gmf.double(), torch.zeros_like(q)), q).to(gmf.dtype)


class DirectModel(nn.Module):
    """A baseline, trained on the moment directly: loss = mse(M_hat, M)."""

    def losses(self, x: torch.Tensor, q: torch.Tensor, m: torch.Tensor, w1: float,
               w2: float) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """(loss, M_hat (batch,), {"mse"}); w1 and w2 do not apply."""
        prediction = self(x, q)
        loss = F.mse_loss(prediction, m)
        return loss, prediction, {"mse": loss}


class B1Model(DirectModel):
    """Baseline 1: M_hat = E(X), no body parameters."""

    def __init__(self, kind: str, window: int, norm: NormStats) -> None:
        super().__init__()
        self.norm = Normaliser(norm)
        self.estimator = Estimator(kind, window)

    def forward(self, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        return self.estimator(self.norm.x(x))  # (batch,), Nm/kg; q unused


class B2Model(DirectModel):
    """Baseline 2, conventional fusion: [body(X), q branch] -> FC head -> M."""

    def __init__(self, kind: str, window: int, norm: NormStats) -> None:
        super().__init__()
        self.norm = Normaliser(norm)
        self.body = estimator_body(kind, window)
        self.q_branch = linear_stack([2, FUSION["q_hidden"]], nn.ReLU, last=True)
        self.head = linear_stack([self.body.features + FUSION["q_hidden"], FUSION["head_hidden"],
                                  1], nn.ReLU, last=False)

    def forward(self, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        features = torch.cat([self.body(self.norm.x(x)), self.q_branch(self.norm.q(q))], 1)
        return self.head(features).squeeze(-1)  # (batch, F + 16) -> (batch,)


class GMFModel(nn.Module):
    """Estimator E, generator G and decoder D; deployed as M_hat = D(E(X), q).

    `invertible` replaces G and D by one `ConditionalMonotoneFlow` and its inverse.
    """

    def __init__(self, kind: str, window: int, norm: NormStats, invertible: bool) -> None:
        super().__init__()
        self.norm = Normaliser(norm)
        self.estimator = Estimator(kind, window)
        self.invertible = invertible
        if invertible:
            self.flow = ConditionalMonotoneFlow()
        else:
            self.generator = ConditionedMLP()
            self.decoder = ConditionedMLP()

    def generate(self, q: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """G(q, M): GMF (batch,) of raw q (batch, 2) and moments M (batch,) in Nm/kg."""
        q = self.norm.q(q)
        return self.flow.generate(m, q) if self.invertible else self.generator(m, q)

    def decode(self, gmf: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """D(GMF, q): moment (batch,) in Nm/kg of GMF (batch,) and raw q (batch, 2)."""
        q = self.norm.q(q)
        return self.flow.decode(gmf, q) if self.invertible else self.decoder(gmf, q)

    def forward(self, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        return self.decode(self.estimator(self.norm.x(x)), q)  # (batch,), Nm/kg

    def map_parameters(self) -> list[nn.Parameter]:
        """Parameters of G and D (or of the flow): what the generalisation stage freezes."""
        return [p for name, p in self.named_parameters() if not name.startswith("estimator.")]

    def losses(self, x: torch.Tensor, q: torch.Tensor, m: torch.Tensor, w1: float,
               w2: float) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """(w1 L1 + w2 L2, M_hat (batch,), {"l1", "l2"}).

        L1 = mse(E(X), G(q, M)) (into E and G); L2 = mse(D(G(q, M), q), M) (into G and D).
        gmf_invertible measures L1 in moment units, through the exact decoder:
        L1 = mse(D(E(X), q), D(G(q, M), q)) = mse(D(E(X), q), M) (into E and the flow); its L2
        is zero to rounding. In GMF units the flow could lower L1 by shrinking its slopes at
        some bodies, which the exact decoder then amplifies back: trained that way on synthetic
        data, the decoded test error was 7x that of the MLP G and D.
        """
        gmf_hat = self.estimator(self.norm.x(x))  # (batch,)
        gmf = self.generate(q, m)  # (batch,)
        prediction = self.decode(gmf_hat, q)
        l1 = F.mse_loss(prediction, m) if self.invertible else F.mse_loss(gmf_hat, gmf)
        l2 = F.mse_loss(self.decode(gmf, q), m)
        return w1 * l1 + w2 * l2, prediction, {"l1": l1, "l2": l2}


def build_model(estimator: str, method: str, window: int,
                norm: NormStats) -> DirectModel | GMFModel:
    """A freshly initialised model of `method` with estimator `estimator`."""
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator {estimator!r} is not one of {ESTIMATORS}")
    if method == "b1":
        return B1Model(estimator, window, norm)
    if method == "b2":
        return B2Model(estimator, window, norm)
    if method in ("gmf", "gmf_invertible"):
        return GMFModel(estimator, window, norm, invertible=method == "gmf_invertible")
    raise ValueError(f"method {method!r} is not one of {METHODS}")


def architecture(estimator: str, method: str) -> dict[str, Any]:
    """Layer sizes of a model, as stored in the weights header."""
    arch: dict[str, Any] = {"estimator": estimator, "method": method,
                            "estimator_sizes": ESTIMATOR_SIZES[estimator]}
    if method == "b2":
        arch["fusion"] = FUSION
    elif method == "gmf":
        arch["gmf_hidden"] = GMF_HIDDEN
        arch["leaky_relu_slope"] = LEAKY_SLOPE
    elif method == "gmf_invertible":
        arch["flow"] = FLOW
        arch["leaky_relu_slope"] = LEAKY_SLOPE
    return arch
