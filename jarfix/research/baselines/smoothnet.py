"""Compared sequence-to-sequence refiners (paper Section V-B, Fig. 8) and a SmoothNet baseline.

Every model here has the interface of :class:`jarfix.refine.model.AngleRefiner`:
``model(angles (B, W) radians, observed (B, W) 0/1) -> refined (B, W) radians``; unobserved samples
are expected filled (``jarfix.numerics.trajectory.fill_missing``).  All of them normalise the input the same way as
``model.py`` (subtract the median of the observed samples of each window), see the same three input
features ``[x, observed, x * observed]`` per frame and predict a residual correction, so only the
architecture differs.  Plain PyTorch, CPU friendly (the Mamba blocks are small re-implementations:
Mamba1 = selective scan with a sequential loop over time, Mamba2 = scalar-decay SSD computed in its
exact quadratic "dual" form; both causal, as in the original papers).

SmoothNet (Zeng et al., ECCV 2022) is re-implemented per angle sequence: a linear temporal encoder over
a window of 32 frames, residual linear blocks, a linear decoder (no observed flag: SmoothNet sees only
the coordinate sequence, here the median-centred filled angles).  ``smoothnet_refine_angles`` refines
whole tracks with the shipped ``weights/smoothnet.pt`` (windows of 32, stride 16, averaged).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from importlib import resources

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from jarfix.numerics.trajectory import fill_missing
from jarfix.refine.model import AngleRefiner, RefinerConfig

SMOOTHNET_FILE = "smoothnet.pt"
SMOOTHNET_CARD = "smoothnet_card.json"


def _features(angles: torch.Tensor, observed: torch.Tensor):
    """(B, W) -> centre (B, 1), features (B, W, 3) exactly as AngleRefiner builds them."""
    obs = observed.to(angles.dtype)
    masked = torch.where(obs > 0, angles, torch.full_like(angles, float("nan")))
    centre = torch.nan_to_num(torch.nanmedian(masked, dim=1, keepdim=True).values)
    x = angles - centre
    return centre, torch.stack([x, obs, x * obs], dim=-1)


class _Residual(nn.Module):
    """Shared wrapper: features -> body (B, W, 3) -> (B, W, d) -> [attention] -> MLP head -> residual."""

    def __init__(self, body: nn.Module, d: int, attention: bool, heads: int = 4, head_hidden: int = 48):
        super().__init__()
        self.config = RefinerConfig()  # only .window (100) is read, by jarfix.refine.windows.refine_angles
        self.body = body
        self.attn = nn.MultiheadAttention(d, heads, batch_first=True) if attention else None
        self.norm = nn.LayerNorm(d) if attention else None
        self.head = nn.Sequential(nn.Linear(d, head_hidden), nn.GELU(), nn.Linear(head_hidden, 1))

    def forward(self, angles, observed):
        _, feats = _features(angles, observed)
        h = self.body(feats)
        if self.attn is not None:
            a, _ = self.attn(h, h, h, need_weights=False)
            h = self.norm(h + a)
        return angles + self.head(h).squeeze(-1)


class _RNN(nn.Module):
    def __init__(self, cell: str, hidden: int, layers: int = 2, bidirectional: bool = False):
        super().__init__()
        cls = {"lstm": nn.LSTM, "gru": nn.GRU}[cell]
        self.rnn = cls(3, hidden, num_layers=layers, batch_first=True, bidirectional=bidirectional)

    def forward(self, x):
        return self.rnn(x)[0]


class _TCN(nn.Module):
    """Non-causal dilated residual TCN (Bai et al. 2018 blocks with 'same' padding)."""

    def __init__(self, channels: int, dilations=(1, 2, 4, 8, 16), kernel: int = 3):
        super().__init__()
        self.inp = nn.Conv1d(3, channels, 1)
        self.blocks = nn.ModuleList()
        for d in dilations:
            pad = d * (kernel - 1) // 2
            self.blocks.append(
                nn.Sequential(
                    nn.Conv1d(channels, channels, kernel, padding=pad, dilation=d),
                    nn.GELU(),
                    nn.Conv1d(channels, channels, kernel, padding=pad, dilation=d),
                    nn.GELU(),
                )
            )

    def forward(self, x):
        h = self.inp(x.transpose(1, 2))
        for b in self.blocks:
            h = h + b(h)
        return h.transpose(1, 2)


class RMSNorm(nn.Module):
    def __init__(self, d: int, eps: float = 1e-5):
        super().__init__()
        self.eps, self.weight = eps, nn.Parameter(torch.ones(d))

    def forward(self, x):
        return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + self.eps) * self.weight


class Mamba1Block(nn.Module):
    """Mamba (Gu & Dao 2023) block: in_proj -> causal depthwise conv -> SiLU -> selective SSM
    (input-dependent Δ, B, C; diagonal A per channel and state) -> gate SiLU(z) -> out_proj."""

    def __init__(self, d_model: int, d_state: int = 8, expand: int = 2, d_conv: int = 4, dt_rank: int | None = None):
        super().__init__()
        di = expand * d_model
        self.di, self.n, self.r = di, d_state, dt_rank or math.ceil(d_model / 16)
        self.in_proj = nn.Linear(d_model, 2 * di, bias=False)
        self.conv = nn.Conv1d(di, di, d_conv, groups=di, padding=d_conv - 1)
        self.x_proj = nn.Linear(di, self.r + 2 * d_state, bias=False)
        self.dt_proj = nn.Linear(self.r, di)
        dt = torch.exp(torch.rand(di) * (math.log(0.1) - math.log(0.001)) + math.log(0.001))
        with torch.no_grad():
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))  # inverse softplus
        self.A_log = nn.Parameter(torch.log(torch.arange(1, d_state + 1, dtype=torch.float32)).repeat(di, 1))
        self.D = nn.Parameter(torch.ones(di))
        self.out_proj = nn.Linear(di, d_model, bias=False)

    def forward(self, u):  # (B, L, d)
        L = u.shape[1]
        x, z = self.in_proj(u).chunk(2, dim=-1)
        x = F.silu(self.conv(x.transpose(1, 2))[..., :L].transpose(1, 2))
        dt, Bm, Cm = self.x_proj(x).split([self.r, self.n, self.n], dim=-1)
        dt = F.softplus(self.dt_proj(dt))  # (B, L, di)
        A = -torch.exp(self.A_log)  # (di, n)
        dA = torch.exp(dt.unsqueeze(-1) * A)  # (B, L, di, n)
        dBx = (dt * x).unsqueeze(-1) * Bm.unsqueeze(2)  # (B, L, di, n)
        h = torch.zeros_like(dA[:, 0])
        hs = []
        for a_t, b_t in zip(dA.unbind(1), dBx.unbind(1)):  # sequential selective scan
            h = a_t * h + b_t  # (unbind: cheap backward)
            hs.append(h)
        y = (torch.stack(hs, 1) * Cm.unsqueeze(2)).sum(-1) + x * self.D
        return self.out_proj(y * F.silu(z))


def _segsum(a):
    """a (..., L) -> (..., L, L) with [t, s] = sum_{s < r <= t} a_r for s <= t, -inf above the diagonal."""
    L = a.shape[-1]
    cs = torch.cumsum(a, -1)
    out = cs[..., :, None] - cs[..., None, :]
    mask = torch.tril(torch.ones(L, L, dtype=torch.bool, device=a.device))
    return out.masked_fill(~mask, float("-inf"))


class Mamba2Block(nn.Module):
    """Mamba-2 (Dao & Gu 2024) block: one projection to (z, x, B, C, Δ), causal conv over (x, B, C),
    SSD with a scalar decay A per head, gated RMSNorm, out_proj.  The scan
    h_t = exp(Δ_t A) h_{t-1} + Δ_t x_t B_tᵀ, y_t = h_t C_t + D x_t is computed exactly in its dual
    (masked quadratic) form y = (L ∘ C Bᵀ) (Δ x), L[t, s] = exp(Σ_{s<r≤t} Δ_r A) — cheap for W = 100."""

    def __init__(self, d_model: int, d_state: int = 16, expand: int = 2, headdim: int = 16, d_conv: int = 4):
        super().__init__()
        di = expand * d_model
        self.di, self.n, self.p = di, d_state, headdim
        self.h = di // headdim
        self.in_proj = nn.Linear(d_model, 2 * di + 2 * d_state + self.h, bias=False)
        cd = di + 2 * d_state
        self.conv = nn.Conv1d(cd, cd, d_conv, groups=cd, padding=d_conv - 1)
        dt = torch.exp(torch.rand(self.h) * (math.log(0.1) - math.log(0.001)) + math.log(0.001))
        self.dt_bias = nn.Parameter(dt + torch.log(-torch.expm1(-dt)))
        self.A_log = nn.Parameter(torch.log(torch.empty(self.h).uniform_(1, 16)))
        self.D = nn.Parameter(torch.ones(self.h))
        self.norm = RMSNorm(di)
        self.out_proj = nn.Linear(di, d_model, bias=False)

    def forward(self, u):  # (B, L, d)
        Bsz, L, _ = u.shape
        z, xBC, dt = self.in_proj(u).split([self.di, self.di + 2 * self.n, self.h], dim=-1)
        xBC = F.silu(self.conv(xBC.transpose(1, 2))[..., :L].transpose(1, 2))
        x, Bm, Cm = xBC.split([self.di, self.n, self.n], dim=-1)
        dt = F.softplus(dt + self.dt_bias)  # (B, L, H)
        A = -torch.exp(self.A_log)  # (H,)
        x = x.view(Bsz, L, self.h, self.p)
        Lmat = torch.exp(_segsum((dt * A).transpose(1, 2)))  # (B, H, L, L)
        scores = Cm @ Bm.transpose(1, 2)  # (B, L, L): C_t . B_s
        xdt = (x * dt.unsqueeze(-1)).permute(0, 2, 1, 3)  # (B, H, L, P)
        y = ((Lmat * scores.unsqueeze(1)) @ xdt).permute(0, 2, 1, 3)
        y = y + x * self.D[:, None]
        y = self.norm(y.reshape(Bsz, L, self.di) * F.silu(z))
        return self.out_proj(y)


class _MambaStack(nn.Module):
    def __init__(self, kind: int, d_model: int, layers: int, **kw):
        super().__init__()
        self.inp = nn.Linear(3, d_model)
        blk = Mamba1Block if kind == 1 else Mamba2Block
        self.layers = nn.ModuleList(blk(d_model, **kw) for _ in range(layers))
        self.norms = nn.ModuleList(RMSNorm(d_model) for _ in range(layers))
        self.out_norm = RMSNorm(d_model)

    def forward(self, x):
        h = self.inp(x)
        for norm, layer in zip(self.norms, self.layers):
            h = h + layer(norm(h))
        return self.out_norm(h)


# Sizes chosen for ~70-100k parameters each (see ARCHITECTURES / n_params).
def build(name: str) -> nn.Module:
    """One of :data:`ARCHITECTURES`, freshly initialised (call torch.manual_seed first)."""
    if name == "BiGRU-Attention":  # the size compared in docs/model.md (the shipped refiner is hidden 32 / 2 heads)
        return AngleRefiner(RefinerConfig(hidden=48, heads=4))
    spec = {
        "TCN": lambda: _Residual(_TCN(48), 48, False),
        "LSTM": lambda: _Residual(_RNN("lstm", 80), 80, False),
        "BiLSTM": lambda: _Residual(_RNN("lstm", 48, bidirectional=True), 96, False),
        "GRU": lambda: _Residual(_RNN("gru", 96), 96, False),
        "BiGRU": lambda: _Residual(_RNN("gru", 56, bidirectional=True), 112, False),
        "TCN-Attention": lambda: _Residual(_TCN(40), 40, True),
        "BiLSTM-Attention": lambda: _Residual(_RNN("lstm", 40, bidirectional=True), 80, True),
        "Mamba1": lambda: _Residual(_MambaStack(1, 64, 2, d_state=8), 64, False),
        "Mamba2": lambda: _Residual(_MambaStack(2, 64, 3, d_state=16, headdim=16), 64, False),
    }
    if name not in spec:
        raise KeyError(f"unknown architecture {name!r}; one of {ARCHITECTURES}")
    return spec[name]()


ARCHITECTURES = (
    "TCN",
    "LSTM",
    "BiLSTM",
    "GRU",
    "BiGRU",
    "TCN-Attention",
    "BiLSTM-Attention",
    "BiGRU-Attention",
    "Mamba1",
    "Mamba2",
)


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# --------------------------------------------------------------------------- SmoothNet


@dataclass
class SmoothNetConfig:
    window: int = 32
    hidden: int = 256  # published SmoothNet: 512
    res_hidden: int = 128  # published: 512 (hidden size inside the residual blocks)
    blocks: int = 3  # published: 3
    dropout: float = 0.0  # published: 0.5 (not needed with fresh synthetic data every step)


class SmoothNet(nn.Module):
    """SmoothNet: Linear(window -> hidden) over time + LeakyReLU, residual blocks
    [Linear(hidden -> res_hidden), LeakyReLU, Dropout, Linear(res_hidden -> hidden), LeakyReLU] + skip,
    Linear(hidden -> window).  One angle sequence at a time (per coordinate in the original), input
    centred by the window median of the observed samples; the observed flag is not an input."""

    def __init__(self, config: SmoothNetConfig | None = None):
        super().__init__()
        self.config = c = config or SmoothNetConfig()
        self.encoder = nn.Sequential(nn.Linear(c.window, c.hidden), nn.LeakyReLU(0.1, inplace=True))
        self.res = nn.ModuleList(
            nn.Sequential(
                nn.Linear(c.hidden, c.res_hidden),
                nn.LeakyReLU(0.1, inplace=True),
                nn.Dropout(c.dropout),
                nn.Linear(c.res_hidden, c.hidden),
                nn.LeakyReLU(0.1, inplace=True),
            )
            for _ in range(c.blocks)
        )
        self.decoder = nn.Linear(c.hidden, c.window)

    def forward(self, angles, observed):
        centre, _ = _features(angles, observed)
        h = self.encoder(angles - centre)
        for b in self.res:
            h = h + b(h)
        return centre + self.decoder(h)


def save_smoothnet(model: SmoothNet, path, extra: dict | None = None) -> None:
    sd = {k: v.detach().clone() for k, v in model.state_dict().items()}
    torch.save({"config": asdict(model.config), "state_dict": sd, "extra": extra or {}}, path)


def load_smoothnet(path=None, device: str = "cpu") -> SmoothNet:
    """The SmoothNet weights (default: the shipped jarfix/weights/smoothnet.pt)."""
    if path is None:
        with resources.as_file(resources.files("jarfix").joinpath("weights", SMOOTHNET_FILE)) as p:
            return load_smoothnet(p, device)
    blob = torch.load(path, map_location=device, weights_only=True)
    m = SmoothNet(SmoothNetConfig(**blob["config"]))
    m.load_state_dict(blob["state_dict"])
    return m.to(device).eval()


_SMOOTHNET: dict = {}


def smoothnet_refine_angles(
    angles, observed=None, model: SmoothNet | None = None, stride: int = 16, batch_size: int = 4096
) -> np.ndarray:
    """Refine whole angle tracks with SmoothNet: (N, T) radians [+ (N, T) observed] -> (N, T) radians.

    Unobserved / NaN samples are linearly interpolated first (``jarfix.numerics.trajectory.fill_missing``); windows
    of 32
    frames at stride 16 (plus one flush with the end) are refined and averaged with equal weights.
    Tracks shorter than 32 frames are reflection-padded.  Rows with nothing observed come back NaN.
    """
    if model is None:
        if "cpu" not in _SMOOTHNET:
            _SMOOTHNET["cpu"] = load_smoothnet()
        model = _SMOOTHNET["cpu"]
    a = np.asarray(angles, float)
    one_d = a.ndim == 1
    a = np.atleast_2d(a)
    obs = np.isfinite(a) if observed is None else np.atleast_2d(np.asarray(observed, bool)) & np.isfinite(a)
    n, T = a.shape
    out = np.full((n, T), np.nan)
    if T == 0:
        return out[0] if one_d else out
    good = obs.sum(1) > 0
    W = model.config.window
    x = fill_missing(np.where(obs, a, np.nan)[good], obs[good]).astype(np.float64)
    o = obs[good]
    if T < W:  # reflection pad at the end (edge for single frames)
        mode = "reflect" if T > 1 else "edge"
        xp = np.pad(x, ((0, 0), (0, W - T)), mode=mode)
        op = np.pad(o, ((0, 0), (0, W - T)), mode=mode)
    else:
        xp, op = x, o
    Tp = xp.shape[1]
    starts = list(range(0, Tp - W + 1, stride))
    if starts[-1] != Tp - W:
        starts.append(Tp - W)
    starts = np.array(starts)
    idx = starts[:, None] + np.arange(W)  # (K, W)
    win = xp[:, idx].reshape(-1, W)  # (n*K, W)
    wob = op[:, idx].reshape(-1, W)
    ys = []
    with torch.inference_mode():
        for i in range(0, len(win), batch_size):
            ys.append(
                model(
                    torch.from_numpy(win[i : i + batch_size]).float(),
                    torch.from_numpy(wob[i : i + batch_size].astype(np.float32)),
                )
                .double()
                .numpy()
            )
    y = (np.concatenate(ys) if ys else np.zeros((0, W))).reshape(len(xp), len(starts), W)
    acc = np.zeros_like(xp)
    cnt = np.zeros(Tp)
    for k, s in enumerate(starts):
        acc[:, s : s + W] += y[:, k]
        cnt[s : s + W] += 1
    res = acc / cnt
    if T < W:
        res = res[:, :T]  # the first T padded samples are the original frames
    out[good] = res
    return out[0] if one_d else out


@dataclass(frozen=True)
class SmoothNetRefiner:
    """The SmoothNet baseline as the refiner of ``--method jar`` (``Settings(refiner=SmoothNetRefiner())``):
    the pipeline calls it on (N, T) angle sequences and their observed flags."""

    window: int = SmoothNetConfig.window

    def __call__(self, angles: np.ndarray, observed: np.ndarray) -> np.ndarray:
        return smoothnet_refine_angles(angles, observed)
