"""Planner factory for evaluation: a name (+ checkpoint) -> (policy, env action mode).

``orca`` is CrowdNav's ORCA robot (velocity actions, safety space 0 as in
CrowdNav's test.py). Learned planners (``crit_lstm``, ``lstm_rl``, ``sarl``,
``cadrl``) load a planner checkpoint (``models.checkpoints``): ``--checkpoint``
if given, else the shipped ``checkpoints/<planner>.pt`` (``dae_<planner>.pt`` with
``--defense dae``; found by :mod:`torchrl_daecrit.resources`, in a checkout or an
installed wheel alike), and act with the one-step lookahead in ``cfg.lookahead`` mode
(``received`` by default; the others are PRIVILEGED, docs/planner.md); with
``cfg.shared_intent`` a team decides in priority order (``planning.intent``, docs/teams.md).
"""
from __future__ import annotations

from pathlib import Path

from ..envs.orca import OrcaPolicy
from ..errors import ConfigError
from ..resources import shipped_file, weights_entry
from .config import EvalConfig

__all__ = ["make_planner", "planner_key", "planner_checkpoint", "defense_checkpoint", "shipped_planner", "weights_record"]


def shipped_planner(planner: str, defense: str = "none") -> Path:
    """Path of the shipped weights for ``planner`` (the DAE-trained ones with ``defense="dae"``)."""
    stem = f"dae_{planner}" if defense == "dae" else planner
    return shipped_file(f"{stem}.pt")


def planner_checkpoint(cfg: EvalConfig) -> Path | None:
    """The checkpoint file ``cfg`` loads (``None`` for ``orca``); not checked for existence."""
    if cfg.planner == "orca":
        return None
    return Path(cfg.checkpoint) if cfg.checkpoint else shipped_planner(cfg.planner, cfg.defense)


def defense_checkpoint(cfg: EvalConfig) -> Path | None:
    """The weight file of ``cfg``'s defense (``None`` when it loads none); not checked for existence."""
    from ..defenses.registry import defense_weights_file

    return defense_weights_file(cfg.defense, cfg.defense_checkpoint)


def weights_record(cfg: EvalConfig) -> dict:
    """Which weights ``cfg`` runs on: ``{"planner": {"path", "sha256"} | None, "defense": ... | None}``.

    The paths are resolved (absolute), so a result file names the exact files used,
    shipped or not; ``None`` for a planner or defense without weights (ORCA, no
    defense, Delorean).
    """
    return {"planner": weights_entry(planner_checkpoint(cfg)), "defense": weights_entry(defense_checkpoint(cfg))}


def planner_key(cfg: EvalConfig) -> tuple:
    """Every field of ``cfg`` that :func:`make_planner` builds its policy from (the checkpoint as the
    path it resolves to): configs with equal keys and equal weight files get interchangeable
    policies, so a policy cache keys on it (``executors.run_cell``)."""
    path = planner_checkpoint(cfg)
    return (cfg.planner, None if path is None else str(path), cfg.lookahead, cfg.shared_intent, cfg.orca_backend)


def make_planner(cfg: EvalConfig):
    """Return ``(policy, action_mode)`` for ``cfg.planner``."""
    if cfg.planner == "orca":
        return OrcaPolicy(safety_space=0.0, orca_backend=cfg.orca_backend), "velocity"
    from ..models.checkpoints import load_planner
    from ..planning.intent import acting_policy

    path = planner_checkpoint(cfg)
    if not path.is_file():
        hint = "" if cfg.checkpoint else " (the shipped weights; pass --checkpoint PATH or train them with `daecrit train`)"
        raise FileNotFoundError(f"planner checkpoint not found: {str(path)!r}{hint}")
    value_net, payload = load_planner(path)
    if payload["config"]["net"] != cfg.planner:
        raise ConfigError(f"checkpoint {str(path)!r} holds a {payload['config']['net']!r} net, not --planner {cfg.planner!r}")
    return acting_policy(value_net, lookahead=cfg.lookahead, shared_intent=cfg.shared_intent), "discrete"
