"""Named sensing presets and the builder :func:`make_sensing` (the numbers and their sources: docs/sensing.md).

A sensing model is a mapping of the :data:`SENSING_KEYS` (absent keys are off);
a preset is a named one. :func:`make_sensing` builds its transforms in a fixed
order: latency, range limit, dropout, velocity bias, Gaussian noise -- so the
delay acts on the true stream, the range cut sees the (delayed) true position,
and the noise is added last.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from torchrl.envs import Compose

from ..errors import ConfigError
from .base import SensingTransform
from .bias import VelocityBias
from .dropout import Dropout
from .latency import Latency
from .mixture import SensingMixture
from .noise import GaussianNoise
from .range_limit import RangeLimit

__all__ = ["IDEAL", "PRESETS", "SENSING_KEYS", "make_sensing", "sensing_params", "sensing_transforms",
           "check_sensing", "is_ideal"]

IDEAL = "ideal"
#: Keys of a sensing model and what each sets (docs/sensing.md).
SENSING_KEYS = {
    "preset": "a preset to start from (the other keys override it)",
    "latency": "delay in steps (int >= 0; 0 = none)",
    "range": "detection range in m (> 0; null = unlimited)",
    "dropout": "per-step probability that a detection is missing",
    "dropout_start": "first step index at which a detection can be missing (int >= 0; 1 = every neighbour "
                     "is acquired at reset, as by a robot that scans before it departs)",
    "velocity_bias": "SD per axis (m/s) of a per-episode, per-obstacle velocity bias",
    "sigma_pos": "position noise SD per axis (m), fresh each step",
    "sigma_vel": "velocity noise SD per axis (m/s), fresh each step",
}
_OFF = {"latency": 0, "range": None, "dropout": 0.0, "dropout_start": 0, "velocity_bias": 0.0, "sigma_pos": 0.0,
        "sigma_vel": 0.0}
#: The named presets (typical sensor values, not a product's guarantee; docs/sensing.md).
PRESETS: dict[str, dict[str, Any]] = {
    IDEAL: {},
    "lidar": {"sigma_pos": 0.05, "sigma_vel": 0.1, "dropout": 0.05, "range": 10.0},
    "radar": {"sigma_pos": 0.15, "sigma_vel": 0.1, "velocity_bias": 0.05, "dropout": 0.1, "range": 20.0},
    "broadcast": {"sigma_pos": 0.5, "sigma_vel": 0.1, "latency": 1, "dropout": 0.1},
}


def sensing_params(spec: str | Mapping | None) -> dict[str, Any]:
    """The full parameter mapping (every :data:`SENSING_KEYS` key but ``preset``) of a preset name or mapping.

    Raises ConfigError naming an unknown preset or key, or a bad value.
    """
    if spec is None:
        spec = IDEAL
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ConfigError(f"unknown sensing preset {spec!r}; valid: {', '.join(PRESETS)}")
        return {**_OFF, **PRESETS[spec]}
    if not isinstance(spec, Mapping):
        raise ConfigError(f"sensing={spec!r} must be a preset name ({', '.join(PRESETS)}) or a mapping of "
                          f"{', '.join(SENSING_KEYS)}")
    for k in spec:
        if k not in SENSING_KEYS:
            raise ConfigError(f"unknown sensing key {k!r}; valid: {', '.join(SENSING_KEYS)}")
    base = spec.get("preset", IDEAL)
    if not isinstance(base, str):
        raise ConfigError(f"sensing preset={base!r} must be a preset name ({', '.join(PRESETS)})")
    params = {**sensing_params(base), **{k: v for k, v in spec.items() if k != "preset"}}
    _build(params, seed=0)  # every value checked by its transform (ConfigError naming it)
    return params


def is_ideal(spec: str | Mapping | None) -> bool:
    """True when ``spec`` adds no sensing transform."""
    return not _build(sensing_params(spec), seed=0)


def _sub_seed(seed: int | None, i: int) -> int | None:
    return None if seed is None else (int(seed) * 1_000_003 + 7_919 * (i + 1)) % (2**31)


def _build(p: Mapping[str, Any], seed: int | None, prefix: str = "sensing") -> list[SensingTransform]:
    out: list[SensingTransform] = []
    lat = p["latency"]
    if isinstance(lat, bool) or not isinstance(lat, int) or lat < 0:
        raise ConfigError(f"sensing latency must be an int >= 0 (steps), got {lat!r}")
    if lat:
        out.append(Latency(lat, state_prefix=f"{prefix}_latency"))
    if p["range"] is not None:
        out.append(RangeLimit(p["range"], state_prefix=f"{prefix}_range"))
    drop = Dropout(p["dropout"], start=p["dropout_start"], state_prefix=f"{prefix}_dropout")
    if drop.probability > 0:
        out.append(drop)
    bias = VelocityBias(p["velocity_bias"], state_prefix=f"{prefix}_velocity")
    if bias.sigma > 0:
        out.append(bias)
    noise = GaussianNoise(p["sigma_pos"], p["sigma_vel"], state_prefix=f"{prefix}_noise")
    if noise.sigma_pos > 0 or noise.sigma_vel > 0:
        out.append(noise)
    for i, t in enumerate(out):
        t.manual_seed(_sub_seed(seed, i))
    return out


def check_sensing(spec: Any) -> str | dict | list:
    """``spec`` normalised for a config: a preset name, a mapping or a list of those (validated).

    A mapping that adds no transform becomes ``"ideal"``.
    """
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise ConfigError("sensing=[] must list at least one preset")
        return [check_sensing(s) for s in spec]
    sensing_params(spec)
    if isinstance(spec, Mapping):
        return IDEAL if is_ideal(spec) else dict(spec)
    return IDEAL if spec is None else spec


def sensing_transforms(spec: Any, seed: int | None = None) -> list:
    """The sensing transforms of ``spec`` (empty for ``ideal``); a list of specs gives one :class:`SensingMixture`."""
    if isinstance(spec, (list, tuple)):
        spec = check_sensing(spec)
        members = [_build(sensing_params(s), _sub_seed(seed, 100 + j), prefix=f"sensing{j}")
                   for j, s in enumerate(spec)]
        names = [s if isinstance(s, str) else f"custom{j}" for j, s in enumerate(spec)]
        return [SensingMixture(members, names)]
    return _build(sensing_params(spec), seed)


def make_sensing(spec: str | Mapping | Sequence | None, seed: int | None = None) -> Compose | None:
    """A ``Compose`` of the sensing transforms of a preset name, a mapping or a list of them; ``None`` for ``ideal``.

    >>> make_sensing("ideal") is None
    True
    >>> [type(t).__name__ for t in make_sensing("broadcast", seed=0)]
    ['Latency', 'Dropout', 'GaussianNoise']
    """
    ts = sensing_transforms(spec, seed)
    return Compose(*ts) if ts else None
