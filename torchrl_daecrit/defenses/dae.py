"""The denoising autoencoder (DAE) and its defense transform [§V, Eq. 5-9].

Input z = (p_{t-1}, v_{t-1}, p_t) in world coordinates (6 numbers per obstacle),
encoder MLP 6-5-4-3, decoder MLP 3-4-5-6 (linear code and output); the last
two outputs are the corrected position p̂_t (Eq. 9). Velocities pass through.

Which p_{t-1}, v_{t-1} the transform feeds is the ``history`` switch:

* ``"oracle"`` — the **true** previous position and velocity
  (``TRUE_PREV_POS`` / ``TRUE_PREV_VEL``), exactly as in training. This
  reproduces the paper, but it is an ORACLE: a real robot does not have the
  clean previous state of an obstacle. Use it for reproduction only.
* ``"recursive"`` — the DAE's own previous output and the previous received
  velocity (deployable; dead-reckons and drifts, docs/defenses.md).
* ``"received"`` — the previous received position (deployable; a persistent
  attack then enters two of the three slots).

In a team with shared intent (docs/teams.md, "The DAE and learned robots") a
teammate's message at t-1 also holds the velocity it then commanded for the step
t-1 -> t. ``announced_rows=n`` feeds that velocity, not v_{t-1}, into the velocity
slot of the first ``n`` rows (the other robots come first in a robot's view): the
announcement reaches the robot with the teammate's velocity report at t (the
received velocity of the row; attacks tamper with positions only). The ORCA
obstacle rows keep the paper's v_{t-1}.
"""
from __future__ import annotations

import os
from typing import Literal

import torch
from torch import nn

from torchrl_daecrit import keys
from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, load_state_into, save_checkpoint
from torchrl_daecrit.errors import ConfigError

__all__ = ["DAE", "DAEDefense", "dae_loss", "DAE_SCHEMA", "DAE_VERSION"]

DAE_SCHEMA = "torchrl_daecrit.dae"
DAE_VERSION = 1
HISTORY_MODES = ("oracle", "recursive", "received")
_ACTIVATIONS = {"relu": nn.ReLU, "leaky_relu": nn.LeakyReLU, "elu": nn.ELU, "tanh": nn.Tanh}


def _mlp(sizes: tuple[int, ...], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(_ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class DAE(nn.Module):
    """Encoder (6, 5, 4, 3) and decoder (3, 4, 5, 6) of §VII-A, Eq. 9.

    Args:
        activation: hidden activation, one of relu | leaky_relu | elu | tanh
            (the paper does not say; docs/defenses.md reports
            leaky_relu with standardised inputs the most robust).
        standardise: if True the input is standardised with the buffers
            ``z_mean``/``z_std`` (set by :meth:`set_standardisation`) and the
            output mapped back, so the module always works in metres.
    """

    def __init__(self, activation: str = "leaky_relu", standardise: bool = True) -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ConfigError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        self.standardise = bool(standardise)
        self.encoder = _mlp((6, 5, 4, 3), activation)
        self.decoder = _mlp((3, 4, 5, 6), activation)
        self.register_buffer("z_mean", torch.zeros(6))
        self.register_buffer("z_std", torch.ones(6))

    @property
    def config(self) -> dict:
        return {"activation": self.activation, "standardise": self.standardise}

    def set_standardisation(self, z: torch.Tensor) -> None:
        """Sets the buffers from clean samples ``z [M, 6]``: one (mean, std) per axis shared by both position slots."""
        pos = torch.cat([z[:, 0:2], z[:, 4:6]], 0)
        p_mean, p_std = pos.mean(0), pos.std(0).clamp_min(1e-3)
        v_mean, v_std = z[:, 2:4].mean(0), z[:, 2:4].std(0).clamp_min(1e-3)
        self.z_mean.copy_(torch.cat([p_mean, v_mean, p_mean]))
        self.z_std.copy_(torch.cat([p_std, v_std, p_std]))

    def forward(self, z_tilde: torch.Tensor) -> torch.Tensor:
        """ẑ = M_dec(M_enc(z̃)) (Eq. 9); ``[..., 6] -> [..., 6]`` in metres."""
        if self.standardise:
            h = self.encoder((z_tilde - self.z_mean) / self.z_std)
            return self.decoder(h) * self.z_std + self.z_mean
        return self.decoder(self.encoder(z_tilde))

    def correct(self, p_prev: torch.Tensor, v_prev: torch.Tensor, p_recv: torch.Tensor) -> torch.Tensor:
        """p̂_t from (p_{t-1}, v_{t-1}, p̃_t), each ``[..., 2]``."""
        return self(torch.cat([p_prev, v_prev, p_recv], -1))[..., 4:6]

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        """Writes a checkpoint (atomic) loadable by :meth:`load`."""
        save_checkpoint(path, schema=DAE_SCHEMA, version=DAE_VERSION, config=self.config,
                        state_dict=self.state_dict(), meta=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> DAE:
        """Reads a checkpoint written by :meth:`save`; errors name the file."""
        payload = load_checkpoint(path, schema=DAE_SCHEMA, version=DAE_VERSION)
        try:
            model = cls(**payload["config"])
        except (TypeError, ValueError) as err:
            raise ConfigError(
                f"checkpoint {str(path)!r} has an invalid DAE config {payload['config']!r}: {err}"
            ) from err
        load_state_into(model, payload["state_dict"], path)
        return model.eval()


def dae_loss(z: torch.Tensor, z_hat: torch.Tensor, lam: float = 8.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """L = L_rec + λ L_pos with per-sample Euclidean norms (Eq. 5-7).

    Returns:
        (L, L_rec, L_pos), each a scalar.
    """
    l_rec = torch.linalg.vector_norm(z - z_hat, dim=-1).mean()
    l_pos = torch.linalg.vector_norm(z[..., 4:6] - z_hat[..., 4:6], dim=-1).mean()
    return l_rec + lam * l_pos, l_rec, l_pos


class DAEDefense(PositionDefense):
    """Corrects every real obstacle at every step with the DAE [§V-B, Alg. 2 l.5-7].

    Args:
        model: a fitted :class:`DAE` (frozen here: evaluated under ``no_grad``).
        history: ``"oracle"`` | ``"recursive"`` | ``"received"`` (module docstring).
            ``"oracle"`` reads ``TRUE_PREV_POS``/``TRUE_PREV_VEL``, ground truth
            that a real robot lacks.
        announced_rows: leading rows whose velocity slot is the teammate's announced
            velocity (module docstring); 0 (default): every row gets v_{t-1}, as in the paper.
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    At reset the received positions pass through (no history yet). A
    non-finite received p_t is replaced in the input by p_{t-1} + dt v_{t-1}.

    Examples:
        >>> defense = DAEDefense.from_checkpoint("checkpoints/dae.pt", history="oracle")
    """

    default_prefix = "dae"

    def __init__(
        self,
        model: DAE,
        history: Literal["oracle", "recursive", "received"] = "oracle",
        announced_rows: int = 0,
        **kwargs,
    ) -> None:
        if history not in HISTORY_MODES:
            raise ConfigError(f"history must be one of {HISTORY_MODES}, got {history!r}")
        if isinstance(announced_rows, bool) or not isinstance(announced_rows, int) or announced_rows < 0:
            raise ConfigError(f"announced_rows must be an integer >= 0, got {announced_rows!r}")
        self.announced_rows = announced_rows
        if not isinstance(model, DAE):
            raise ConfigError(f"model must be a DAE, got {type(model).__name__}")
        self.history = history
        self.oracle_keys = (keys.TRUE_PREV_POS, keys.TRUE_PREV_VEL) if history == "oracle" else ()
        super().__init__(**kwargs)
        self.model = model
        self.model.requires_grad_(False)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, history: str = "oracle", **kwargs) -> DAEDefense:
        """Builds the defense from a checkpoint written by :meth:`DAE.save`."""
        return cls(DAE.load(path), history=history, **kwargs)

    def state_shapes(self):
        return {"prev_recv": ((2,), None)}

    def init_state(self, inp: DefenseInput, est):
        return {"prev_recv": est}

    def advance_state(self, inp: DefenseInput, state):
        if self.history == "oracle":
            p_prev = inp.get(keys.TRUE_PREV_POS, None)
            v_prev = inp.get(keys.TRUE_PREV_VEL, None)
            if p_prev is None or v_prev is None:
                raise KeyError(
                    f"DAEDefense(history='oracle') needs {keys.TRUE_PREV_POS!r} and {keys.TRUE_PREV_VEL!r} "
                    "(ground truth from the env); use history='recursive' or 'received' without them"
                )
            p_prev = torch.nan_to_num(p_prev, nan=0.0, posinf=0.0, neginf=0.0)
            v_prev = torch.nan_to_num(v_prev, nan=0.0, posinf=0.0, neginf=0.0)
        elif self.history == "recursive":
            p_prev, v_prev = state["prev_est"], state["prev_vel"]
        else:
            p_prev, v_prev = state["prev_recv"], state["prev_vel"]
        if self.announced_rows:  # the teammates' announced velocity for the step into t
            n = self.announced_rows
            # a row missing at t (dropped detection, NaN/inf) keeps v_{t-1}: its sanitised
            # velocity reads 0, which would pin the prediction to p_{t-1}
            heard = inp.valid[..., :n].unsqueeze(-1)
            v_prev = torch.cat([torch.where(heard, inp.vel[..., :n, :], v_prev[..., :n, :]), v_prev[..., n:, :]], -2)
        pred = p_prev + self.dt * v_prev
        p_in = torch.where(inp.valid.unsqueeze(-1), inp.pos, pred)
        dtype = next(self.model.parameters()).dtype
        with torch.no_grad():
            est = self.model.correct(p_prev.to(dtype), v_prev.to(dtype), p_in.to(dtype)).to(inp.pos.dtype)
        est = torch.where(torch.isfinite(est), est, pred)
        return est, inp.mask.clone(), {"prev_recv": p_in}

    def __repr__(self) -> str:
        announced = f", announced_rows={self.announced_rows}" if self.announced_rows else ""
        return f"DAEDefense(history={self.history!r}{announced}, activation={self.model.activation!r})"
