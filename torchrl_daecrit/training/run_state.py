"""A value-training run's folder and its resumable state.

``RUN_DIR`` holds ``config.yaml``, ``tb/``, ``train_state.pt``, ``planner.pt``
and ``metrics.json``. :meth:`RunDir.prepare` decides, before anything is
written, whether the run may start there:

* a folder that already holds a run (any of those files) is refused unless
  the run is resumed (``--resume``) or started over (``--force``, which
  removes the old outputs first);
* temp files that a killed atomic write left behind (``.train_state.pt.*.tmp``
  and the like) are removed when the run opens its folder.

:func:`save_state` / :func:`restore_state` write and read ``train_state.pt``
for a :class:`~.learner.Learner` (:mod:`.checkpoints`); :func:`restore_state`
checks everything in the file against this run before it changes anything.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import torch
import yaml
from tensordict import TensorDict

from ..checkpoint_io import atomic_write_text, load_state_into, remove_stale_temps
from ..errors import ConfigError
from .checkpoints import load_train_state, pad_replay, save_train_state
from .learner import Learner

__all__ = ["RunDir", "RUN_FILES", "save_state", "restore_state"]

#: The files of a run folder (besides ``tb/``).
RUN_FILES = ("config.yaml", "train_state.pt", "planner.pt", "metrics.json")


class RunDir:
    """The output folder of one run; see the module docstring."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @property
    def train_state(self) -> Path:
        return self.path / "train_state.pt"

    def existing(self) -> list[str]:
        """The run files already in the folder."""
        return [name for name in RUN_FILES if (self.path / name).exists()]

    def prepare(self, resume: bool, force: bool) -> None:
        """Refuse a folder holding another run (unless ``resume`` / ``force``); writes nothing."""
        if resume and force:
            raise ConfigError("give either --resume (continue the run) or --force (start it over), not both")
        if self.path.exists() and not self.path.is_dir():
            raise ConfigError(f"run folder {str(self.path)!r} is an existing file, not a folder")
        have = self.existing()
        if have and not (resume or force):
            raise ConfigError(f"run folder {str(self.path)!r} already holds a run ({', '.join(have)}); "
                              f"use --resume {str(self.path)} to continue it or --force to start it over")

    def open(self, cfg: dict, force: bool) -> None:
        """Create the folder, clear stale temp files (and, with ``force``, the old run), write ``config.yaml``."""
        self.path.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.path, RUN_FILES)
        if force:
            for name in RUN_FILES:
                (self.path / name).unlink(missing_ok=True)
            if (self.path / "tb").is_dir():
                shutil.rmtree(self.path / "tb")
        atomic_write_text(self.path / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))


def save_state(path: Path, cfg: dict, state: dict, learner: Learner) -> None:
    """Write ``train_state.pt`` atomically (the replay memory up to its filled length)."""
    save_train_state(
        path,
        config=cfg,
        state=state,
        value_net=learner.value_net,
        loss=learner.loss,
        optimizer=learner.optim,
        replay=learner.rb,
        explorer=learner.explorer,
        updater_counter=int(getattr(learner.updater, "counter", 0)),
    )


def _resume_error(path: Path, what: str, err: Exception) -> ConfigError:
    return ConfigError(f"cannot resume from {str(path)!r}: {what}: {err}")


def restore_state(path: Path, cfg: dict, learner: Learner) -> dict:
    """Restore ``learner`` from ``train_state.pt``; returns the run's saved ``state``.

    Every part of the file is checked against this run (nets, target params,
    optimizer, replay memory) before anything is restored: on an error
    ``learner`` is unchanged.
    """
    # Every weight is checked against this run's net before anything is restored (errors name the file).
    payload = load_train_state(path, learner.value_net)
    try:
        target = TensorDict(payload["target_params"]).unflatten_keys(".")
        if set(target.keys(True, True)) != set(learner.loss.target_value_network_params.keys(True, True)):
            raise ValueError("its target-network parameters do not match this run's net")
    except (TypeError, ValueError, RuntimeError) as err:
        raise ConfigError(f"cannot resume from {str(path)!r}: {err}") from err
    replay = payload["replay"]
    if replay is not None:
        try:
            replay = pad_replay(replay, learner.capacity)
        except (KeyError, TypeError, ValueError) as err:
            raise _resume_error(path, "its replay memory does not fit", err) from err
    optim_state = payload["optimizer"]
    probe = torch.optim.SGD(learner.loss.value_network_params.values(True, True), lr=cfg["rl"]["lr"])
    try:
        probe.load_state_dict(optim_state)  # a throwaway optimizer: the real one is only touched below
    except (ValueError, KeyError, RuntimeError, TypeError) as err:
        raise _resume_error(path, "its optimizer state does not fit", err) from err
    state = payload["state"]
    load_state_into(learner.value_net, payload["value_net"], path, what=f"this run's {cfg['net']} net")
    learner.loss.target_value_network_params.update_(target)
    learner.optim.load_state_dict(optim_state)
    if replay is not None:
        learner.rb.load_state_dict(replay)
    ex = payload["explorer"]
    learner.explorer.steps_done = ex["steps_done"]
    learner.explorer.set_epsilon(ex["eps"])
    learner.explorer.generator.set_state(ex["generator"])
    learner.updater.counter = payload["updater_counter"]
    learner.invalidate_cache()  # new buffer rows and target params: the update cache is rebuilt
    torch.set_rng_state(payload["torch_rng"])
    return state
