# Refit the PID-Piper predictor on ORCA data sensed with the 'broadcast' preset (docs/sensing-defenses.md):
# windows of received (p, v), target the true p_t (windows with a missing entry left out); sizes
# and seeds as recipes/pid_piper.yaml (138,500 samples, 3 seeds).
stage: dae
name: pid_piper_broadcast
model: pid_piper
sensing: broadcast
seeds: 3
out: out/sensing_defenses/broadcast/pid_piper.pt
