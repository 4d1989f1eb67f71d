"""Two-stage value training (Algorithm 1 l. 9-45): :class:`ValueTrainer` runs one recipe in a run folder.

It composes the parts of the training package, in the style of TorchRL's
sota-implementations:

* :mod:`.learner`: value net, :class:`~.loss.ValueLoss`, ``HardUpdate``, SGD,
  ``TensorDictReplayBuffer`` and the epsilon schedule;
* :mod:`.envs`: the recipe's batched env with the frozen defense in the loop,
  and the validation runs;
* :mod:`.imitation`: stage 1, ORCA demonstrations, MC value targets, ``epochs``
  of SGD (lr 0.01); or a warm start from ``init.checkpoint`` (fine-tuning);
* :mod:`.rl_loop`: stage 2, value RL with a ``Collector``;
* :mod:`.run_state`: the run folder (refuses to overwrite a run unless
  ``resume`` / ``force``) and ``train_state.pt`` (written atomically after
  imitation, every ``checkpoint.every`` episodes and at the end; ``resume=True``
  continues from it).

Every check (the run folder, a resumed state, the warm-start and defense
weights) runs before anything is written. TensorBoard logs
(``torchrl.record.loggers.TensorboardLogger``) go to ``RUN/tb``.
"""
from __future__ import annotations

import copy
from pathlib import Path

import torch
from torchrl.record.loggers import TensorboardLogger

from .. import __version__
from ..checkpoint_io import atomic_write_json
from ..models.checkpoints import check_planner_for, load_planner_into, save_planner
from ..provenance import git_commit
from .envs import check_defense, lookahead_of, validate
from .imitation import IL_DOMAIN, imitation_stage
from .learner import Learner
from .rl_loop import RL_DOMAIN, rl_stage
from .run_state import RunDir, restore_state, save_state

__all__ = ["ValueTrainer", "RL_DOMAIN", "IL_DOMAIN"]


class ValueTrainer:
    """Runs one recipe in ``run_dir``; see the module docstring.

    Args:
        cfg: a resolved config (``training.config.load_recipe``).
        run_dir: output folder (``config.yaml``, ``tb/``, ``train_state.pt``,
            ``planner.pt``, ``metrics.json``).
        quiet: no progress bars.
        resume: continue from ``run_dir/train_state.pt`` (a fresh start if there is none).
        force: start over in a folder that holds a run (its old outputs are removed).
    """

    def __init__(self, cfg: dict, run_dir: str | Path, quiet: bool = False, resume: bool = False,
                 force: bool = False):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.quiet = quiet
        self.resume = resume
        self.force = force
        self.dir = RunDir(self.run_dir)
        torch.set_num_threads(cfg.get("threads", 1))
        torch.manual_seed(cfg["seed"])
        self.learner = Learner(cfg)
        self._logger = None  # created on first use, after the run folder is checked (it writes RUN/tb)
        self.state = {"phase": "start", "episodes": 0, "env_episode_counter": 0, "updates": 0, "wall_s": 0.0,
                      "validation": [], "il_counts": None}

    # The learner's parts, as attributes of the trainer.
    value_net = property(lambda self: self.learner.value_net)
    loss = property(lambda self: self.learner.loss)
    updater = property(lambda self: self.learner.updater)
    optim = property(lambda self: self.learner.optim)
    rb = property(lambda self: self.learner.rb)
    explorer = property(lambda self: self.learner.explorer)

    @property
    def logger(self) -> TensorboardLogger:
        """The run's TensorBoard logger (``RUN/tb``), created on first use."""
        if self._logger is None:
            self._logger = TensorboardLogger(exp_name="tb", log_dir=str(self.run_dir))
        return self._logger

    def validate(self, cases: int, seed: int, obstacles) -> dict:
        return validate(self.value_net, self.cfg, cases, seed, obstacles)

    def _save(self) -> None:
        save_state(self.dir.train_state, self.cfg, self.state, self.learner)

    def _load(self) -> None:
        self.state = restore_state(self.dir.train_state, self.cfg, self.learner)

    # ------------------------------------------------------------------ stages
    def _warm_start(self, init) -> None:
        """Fine-tuning: RL starts from a trained planner instead of imitation."""
        load_planner_into(self.value_net, init)
        self.learner.copy_to_target()
        self.state.update(phase="il_done", init_checkpoint=str(init))
        self._save()

    def _imitation(self) -> None:
        init = self.cfg["init"]["checkpoint"]
        if init is not None:
            return self._warm_start(init)
        if self.cfg["imitation"]["episodes"] == 0:
            self.state["phase"] = "il_done"
            return None
        imitation_stage(self.cfg, self.learner, self.logger, self.state, quiet=self.quiet)
        self._save()
        return None

    def _rl(self) -> None:
        rl_stage(self.cfg, self.learner, self.state, self.logger, save=self._save, validate=self.validate,
                 quiet=self.quiet)

    # ------------------------------------------------------------------ run
    def _preflight(self) -> bool:
        """Every check before anything is written; returns whether a saved state was restored."""
        self.dir.prepare(self.resume, self.force)
        restored = False
        if self.resume and self.dir.train_state.exists():
            self._load()  # checks the whole file against this run first; changes nothing on an error
            restored = True
        init = self.cfg["init"]["checkpoint"]
        if init is not None and self.state["phase"] == "start":
            check_planner_for(self.value_net, init)
        check_defense(self.cfg)
        return restored

    def run(self) -> dict:
        """Run (or resume) every stage; return the final metrics (also in ``metrics.json``)."""
        restored = self._preflight()
        self.dir.open(self.cfg, force=self.force)
        resumed_from = self.state["episodes"] if restored else None
        if self.state["phase"] == "start":
            self._imitation()
        self._rl()
        self.state["phase"] = "done"
        self._save()
        fe = self.cfg["final_eval"]
        final = self.validate(fe["cases"], fe["seed"], self.cfg["env"]["obstacles"]) if fe["cases"] else {}
        meta = {
            "recipe": self.cfg["name"],
            "commit": git_commit() or "unknown",
            "version": __version__,
            "episodes": self.state["episodes"],
            "resumed_from_episode": resumed_from,
            "updates": self.state["updates"],
            "wall_s_rl": self.state["wall_s"],
            "il_total_s": self.state.get("il_total_s"),
            "il_counts": self.state.get("il_counts"),
            "init_checkpoint": self.state.get("init_checkpoint"),
            "final_eval": {"cases": fe["cases"], "seed": fe["seed"], "obstacles": self.cfg["env"]["obstacles"], **final},
            "validation": self.state["validation"],
        }
        mode = lookahead_of(self.cfg)
        if mode != "received":  # the result files name a PRIVILEGED training / evaluation mode
            meta["lookahead"] = f"{mode} (PRIVILEGED: the behaviour policy and the evaluations read ground truth)"
        if self.cfg.get("shared_intent", False):  # the team decided in priority order (docs/teams.md)
            meta["shared_intent"] = True
        if self.cfg.get("sensing", "ideal") != "ideal":  # the training env's sensing (docs/sensing.md)
            meta["sensing"] = copy.deepcopy(self.cfg["sensing"])
        if self.cfg.get("attack", {}).get("names", "none") != "none":  # attacks in the training loop
            meta["attack"] = copy.deepcopy(self.cfg["attack"])
        d = self.cfg["defense"]
        defense = None if d["name"] == "none" else copy.deepcopy(d)
        save_planner(self.run_dir / "planner.pt", self.value_net, net=self.cfg["net"], defense=defense, meta=meta)
        atomic_write_json(self.run_dir / "metrics.json", meta, indent=1)
        self.logger.log_metrics({f"final/{k}": v for k, v in final.items() if v is not None}, step=self.state["episodes"])
        return meta
