# Refit the PID-Piper predictor on ORCA data sensed with the 'lidar' preset (docs/sensing-defenses.md):
# windows of received (p, v), target the true p_t (windows with a missing entry left out); sizes
# and seeds as recipes/pid_piper.yaml (138,500 samples, 3 seeds).
stage: dae
name: pid_piper_lidar
model: pid_piper
sensing: lidar
seeds: 3
out: out/sensing_defenses/lidar/pid_piper.pt
