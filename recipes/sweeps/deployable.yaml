# The deployable defense on Table II's attacks, the held-out attacks and the limitation probes
# (docs/deployable-defense.md): the grid of
#   python scripts/eval_deployable.py --checkpoint checkpoints/crit_lstm_ft15.pt --sets 15 --cases 200 \
#       --defenses deployable --conditions table2,unseen,limits
# as a sweep (same EvalConfigs, cases, attack seeds and metrics; rows in long format):
#   daecrit sweep recipes/sweeps/deployable.yaml --out out/sweep_deployable
# Add defenses (e.g. kalman, {name: dae, history: recursive}) to compare them on the same cases.
name: deployable
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_ft15.pt, label: crit_lstm_ft15}
defenses: [deployable]
attacks:
  # Table II (Sec. VII-C parameters), all obstacles from step 1
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: percentage, scale: 1.25, label: percentage}
  - {name: zero, label: zero}
  - {name: delay, scale: 1, label: delay}
  - {name: rotation, label: rotation}
  - {name: physical_removal, label: physical_removal}
  # held-out attacks (in no training mixture)
  - {name: slow_drift, options: {rate: 0.05}, label: slow_drift}
  - {name: freeze, label: freeze}
  - {name: ghost_offset, options: {offset: 1.0}, label: ghost_offset}
  - {name: repel, options: {distance: 1.0}, label: repel}
  # limitation probes: attacks from step 0; removal that also copies the velocity
  - {name: biased, scale: 1.0, start: 0, label: "biased@0"}
  - {name: zero, start: 0, label: "zero@0"}
  - {name: physical_removal, options: {copy_velocity: true}, label: removal+vel}
obstacles: [1-15]
seeds: [0]
sets: 15
cases: 200
