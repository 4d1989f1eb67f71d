# Refit the DAE defense on ORCA data sensed with the 'lidar' preset, with a SENSED history
# (docs/sensing-defenses.md): input (received p_{t-1}, v_{t-1}, sensed p_t + training attack),
# target the true state; evaluate it with the defense's history=received (--dae-history received).
# The paper's sample counts and seeds as recipes/dae.yaml.
stage: dae
name: dae_sensed_lidar
model: dae
sensing: lidar
dae_history: sensed
seeds: 10
out: out/sensing_defenses/lidar/dae_sensed.pt
