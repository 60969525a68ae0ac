"""CSO-ASTGCN (Yao et al. 2025): adaptive spatio-temporal graph convolution for motion prediction.

Layout: dimensionality-elevation block -> N basic units -> dimensionality-reduction block, plus a
residual connection to the last observed pose. A basic unit holds two parallel ASF-GC modules
(adaptive spatial graph convolution with spatial-sensitive feature enhancement) and one DT-GC
module (dynamic temporal graph convolution). Tensors inside are [B, C, T, J].

ASF-GC (per branch): F_s = S W_f; reduced joint features r = S W_r pooled over time; the dynamic
constraint M_s[i, j] = MLP([r_i, r_j]); M_d = tanh(D_s) + mu softmax(M_s), D_s initialised from
the skeleton adjacency and learnt; frame-wise aggregation M_d F_s[t]; then the enhancement:
channel sensitivity k_c (pooling over T, J), spatial sensitivity k_s (pooling over C), fused by
product, then direction-wise sensitivities k_h, k_w (coordinate attention along T and J).
The two branches are evaluated together as grouped convolutions.

DT-GC: the same over time: M_T from pairs of frame features, A_T = tanh(D_T) + mu softmax(M_T),
D_T initialised to a banded (neighbouring frames) matrix, then a sliding temporal convolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

ABLATIONS = {
    "A": dict(use_asfgc=False),  # no ASF-GC
    "B": dict(use_dtgc=False),  # no DT-GC
    "C": dict(use_static=False),  # no static (skeleton / banded) constraints
    "D": dict(use_enhancement=False),  # no spatial-sensitive feature enhancement
    "E": dict(),  # full model
}


@dataclass
class ASTGCNConfig:
    """CSO-ASTGCN hyper-parameters.

    Attributes:
        input_n, output_n: observed / predicted frames.
        n_joints: J.
        channels: hidden width C of the basic units.
        layers: number N of basic units.
        reduce_dim: width of the reduced features feeding the dynamic-constraint MLPs.
        attn_reduction: channel reduction of the enhancement MLPs.
        temporal_kernel: kernel of DT-GC's sliding temporal convolution.
        dropout: dropout after each unit.
        use_asfgc, use_dtgc, use_static, use_enhancement: ablation switches.
        relative_input: also feed x - x_last to the elevation block.
        relative_scale: gain on x - x_last (normalised displacements are small next to the
            normalised positions that dominate the units' LayerNorms).
        adjacency: optional [J, J] static skeleton prior (default: identity + chain of joints).
        output_dct: 0 maps the input frames' features to the output frames with one linear map
            over time; k > 0 maps them to the first k DCT coefficients of the output residual
            trajectory instead (a smooth, low-rank output, as the DCT-domain predictors do).
        linear_skip: also add a learned linear map over time of the input displacements
            x - x_last to the output (one [input_n -> output_n] matrix shared by every joint and
            coordinate, zero at the start): a linear extrapolator beside the graph units, which
            then learn what it leaves (the strong linear predictors' part, siMLPe's core).
    """

    input_n: int = 10
    output_n: int = 25
    n_joints: int = 25
    channels: int = 64
    layers: int = 6
    reduce_dim: int = 8
    attn_reduction: int = 4
    temporal_kernel: int = 3
    dropout: float = 0.1
    use_asfgc: bool = True
    use_dtgc: bool = True
    use_static: bool = True
    use_enhancement: bool = True
    relative_input: bool = True
    relative_scale: float = 1.0
    adjacency: list | None = None
    output_dct: int = 0
    linear_skip: bool = False

    def __post_init__(self):
        for k in ("input_n", "output_n", "n_joints", "channels", "layers", "reduce_dim"):
            if int(getattr(self, k)) < 1:
                raise ValueError(f"ASTGCNConfig.{k} must be >= 1")
        if self.channels % self.attn_reduction:
            raise ValueError("ASTGCNConfig.channels must be divisible by attn_reduction")
        if self.temporal_kernel % 2 == 0:
            raise ValueError("ASTGCNConfig.temporal_kernel must be odd")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("ASTGCNConfig.dropout must be in [0, 1)")
        if not (self.use_asfgc or self.use_dtgc):
            raise ValueError("ASTGCNConfig needs at least one of ASF-GC and DT-GC")
        if not 0 <= self.output_dct <= self.output_n:
            raise ValueError("ASTGCNConfig.output_dct must be in [0, output_n]")
        if self.adjacency is not None and np.shape(self.adjacency) != (self.n_joints,) * 2:
            raise ValueError(f"ASTGCNConfig.adjacency must be [{self.n_joints}, {self.n_joints}]")

    @classmethod
    def ablation(cls, letter: str, **kw) -> "ASTGCNConfig":
        """The paper's ablation variants: A no ASF-GC, B no DT-GC, C no static constraints,
        D no feature enhancement, E full."""
        if letter not in ABLATIONS:
            raise ValueError(f"ablation must be one of {sorted(ABLATIONS)}, got {letter!r}")
        return cls(**{**kw, **ABLATIONS[letter]})


def _normalised(a: np.ndarray) -> torch.Tensor:
    d = 1.0 / np.sqrt(a.sum(1))
    return torch.tensor(d[:, None] * a * d[None, :], dtype=torch.float32)


def _grouped(g: int, n_in: int, n_out: int) -> nn.Parameter:
    """[G, n_in, n_out] weights of G independent linear maps."""
    return nn.Parameter(torch.randn(g, n_in, n_out) / n_in**0.5)


class PairConstraint(nn.Module):
    """Dynamic constraints M[., g, i, j] = MLP_g([r_i, r_j]) of G groups; r: [B, N, G, d]."""

    def __init__(self, groups: int, d: int):
        super().__init__()
        self.w = _grouped(groups, d, 2 * d)  # first layer, split into the r_i and r_j halves
        self.b = nn.Parameter(torch.zeros(groups, d))
        self.w_out = nn.Parameter(torch.randn(groups, d) / d**0.5)

    def forward(self, r: torch.Tensor) -> torch.Tensor:
        ac = torch.matmul(r.transpose(1, 2), self.w)  # [B, G, N, 2d] (matmuls: fewer ops than einsum)
        a, c = ac.chunk(2, dim=-1)
        z = torch.tanh(a[:, :, :, None] + c[:, :, None] + self.b[:, None, None])  # [B, G, N, N, d]
        return torch.matmul(z, self.w_out[:, None, :, None]).squeeze(-1)  # [B, G, N, N]


class Enhancement(nn.Module):
    """Spatial-sensitive feature enhancement of G groups; x: [B, G, T, J, C]."""

    def __init__(self, groups: int, channels: int, reduction: int):
        super().__init__()
        g, c, m = groups, channels, channels // reduction
        self.c1, self.c2 = _grouped(g, c, m), _grouped(g, m, c)  # channel sensitivity MLP
        self.spatial = nn.Parameter(torch.tensor([[1.0, 0.0]]).repeat(g, 1)[:, :, None, None])
        self.coord = _grouped(g, c, m)
        self.coord_h, self.coord_w = _grouped(g, m, c), _grouped(g, m, c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = x.shape[2]
        pooled = x.mean((2, 3))  # [B, G, C]
        hidden = torch.relu(torch.matmul(pooled[:, :, None], self.c1))  # [B, G, 1, M]
        k_c = torch.sigmoid(torch.matmul(hidden, self.c2))[:, :, 0]  # [B, G, C] channel sensitivity
        w = self.spatial
        k_s = torch.sigmoid(w[:, 0] * x.mean(-1) + w[:, 1])  # [B, G, T, J] spatial sensitivity
        y = x * k_c[:, :, None, None] * k_s[..., None]  # fused by element-wise product
        z = torch.cat([y.mean(3), y.mean(2)], dim=2)  # [B, G, T + J, C]
        z = nn.functional.hardswish(torch.matmul(z, self.coord))
        k_h = torch.sigmoid(torch.matmul(z[:, :, :t], self.coord_h))  # [B, G, T, C]
        k_w = torch.sigmoid(torch.matmul(z[:, :, t:], self.coord_w))  # [B, G, J, C]
        return y * k_h[:, :, :, None] * k_w[:, :, None]


class ASFGC(nn.Module):
    """`groups` parallel adaptive spatial graph convolutions, summed; x: [B, T, J, C]."""

    def __init__(self, cfg: ASTGCNConfig, adjacency: np.ndarray, groups: int = 2):
        super().__init__()
        c, d, g = cfg.channels, cfg.reduce_dim, groups
        self.g = g
        self.transform = nn.Linear(c, g * c)  # F_s = S W_f, per branch
        self.reduce = nn.Linear(c, g * d)
        self.pairs = PairConstraint(g, d)
        self.static = nn.Parameter(_normalised(adjacency).repeat(g, 1, 1)) if cfg.use_static else None
        self.mu = nn.Parameter(torch.ones(g, 1, 1))
        self.enhance = Enhancement(g, c, cfg.attn_reduction) if cfg.use_enhancement else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, j, c = x.shape
        f = self.transform(x).view(b, t, j, self.g, c).permute(0, 3, 1, 2, 4)  # [B, G, T, J, C]
        r = self.reduce(x.mean(1)).view(b, j, self.g, -1)
        m = self.mu * torch.softmax(self.pairs(r), dim=-1)  # [B, G, J, J]
        if self.static is not None:
            m = m + torch.tanh(self.static)
        out = torch.matmul(m[:, :, None], f)  # frame-wise aggregation, [B, G, T, J, C]
        if self.enhance is not None:
            out = self.enhance(out)
        return out.sum(1)


class DTGC(nn.Module):
    """Dynamic temporal graph convolution, then a sliding temporal convolution; x: [B, T, J, C]."""

    def __init__(self, cfg: ASTGCNConfig):
        super().__init__()
        c, d, t = cfg.channels, cfg.reduce_dim, cfg.input_n
        self.transform = nn.Linear(c, c)
        self.reduce = nn.Linear(c, d)
        self.pairs = PairConstraint(1, d)
        band = (np.abs(np.subtract.outer(np.arange(t), np.arange(t))) <= 1).astype(float)
        self.static = nn.Parameter(_normalised(band)) if cfg.use_static else None
        self.mu = nn.Parameter(torch.ones(1))
        self.k = cfg.temporal_kernel
        self.tconv = nn.Linear(self.k * c, c)  # kernel k over time, taps stacked on channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = x.shape[1]
        f = self.transform(x)
        r = self.reduce(x.mean(2))[:, :, None]  # [B, T, 1, d]
        a = self.mu * torch.softmax(self.pairs(r)[:, 0], dim=-1)  # [B, T, T]
        if self.static is not None:
            a = a + torch.tanh(self.static)
        b, _, j, c = f.shape
        out = torch.relu(torch.matmul(a, f.reshape(b, t, j * c)).view(b, t, j, c))
        p = self.k // 2
        out = nn.functional.pad(out, (0, 0, 0, 0, p, p))
        return self.tconv(torch.cat([out[:, i : i + t] for i in range(self.k)], dim=-1))


class BasicUnit(nn.Module):
    """Two parallel ASF-GC modules, then DT-GC, with a residual connection; x: [B, T, J, C]."""

    def __init__(self, cfg: ASTGCNConfig, adjacency: np.ndarray):
        super().__init__()
        c = cfg.channels
        self.spatial = ASFGC(cfg, adjacency) if cfg.use_asfgc else None
        self.norm_s = nn.LayerNorm(c) if cfg.use_asfgc else None
        self.temporal = DTGC(cfg) if cfg.use_dtgc else None
        self.norm_t = nn.LayerNorm(c) if cfg.use_dtgc else None
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        if self.spatial is not None:
            h = nn.functional.gelu(self.norm_s(self.spatial(h)))
        if self.temporal is not None:
            h = nn.functional.gelu(self.norm_t(self.temporal(h)))
        return x + self.drop(h)


class ASTGCN(nn.Module):
    """x [B, input_n, J, 3] (normalised) -> [B, output_n, J, 3]."""

    def __init__(self, cfg: ASTGCNConfig):
        super().__init__()
        self.cfg = cfg
        if cfg.adjacency is not None:
            adj = np.asarray(cfg.adjacency, dtype=float)
        else:
            n = cfg.n_joints
            adj = np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
        self.elevate = nn.Linear(6 if cfg.relative_input else 3, cfg.channels)
        self.units = nn.Sequential(*[BasicUnit(cfg, adj) for _ in range(cfg.layers)])
        self.time_out = nn.Linear(cfg.input_n, cfg.output_dct or cfg.output_n)
        if cfg.output_dct:
            from hrc_planner.motion.simlpe import dct_matrix

            idct = torch.tensor(dct_matrix(cfg.output_n)[: cfg.output_dct], dtype=torch.float32)  # [K, T_out]
            self.register_buffer("idct", idct, persistent=False)
        else:
            self.idct = None
        self.reduce = nn.Linear(cfg.channels, 3)
        nn.init.xavier_uniform_(self.reduce.weight, gain=1e-8)
        nn.init.zeros_(self.reduce.bias)
        self.skip = nn.Linear(cfg.input_n, cfg.output_n, bias=False) if cfg.linear_skip else None
        if self.skip is not None:
            nn.init.zeros_(self.skip.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = x[:, -1:]
        h = torch.cat([x, (x - last) * self.cfg.relative_scale], dim=-1) if self.cfg.relative_input else x
        h = self.units(self.elevate(h))  # [B, T, J, C]
        h = self.time_out(h.transpose(1, 3))  # [B, C, J, T_out] (or [B, C, J, K] DCT coefficients)
        if self.idct is not None:
            h = h @ self.idct
        h = h.transpose(1, 3)  # [B, T_out, J, C]
        out = last + self.reduce(h)
        if self.skip is not None:
            out = out + self.skip((x - last).transpose(1, 3)).transpose(1, 3)  # [B, T_out, J, 3]
        return out
