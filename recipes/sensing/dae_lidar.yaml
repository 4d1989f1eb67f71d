# Refit the DAE defense on ORCA data sensed with the 'lidar' preset (docs/sensing-defenses.md): input
# (true p_{t-1}, v_{t-1}, sensed p_t + training attack), target the true state; the paper's sample
# counts and seeds as recipes/dae.yaml (138,500 training samples, 10 seeds; training seed 0,
# validation seed 1). Use it with the defense's history=oracle (the paper's setting).
stage: dae
name: dae_lidar
model: dae
sensing: lidar
dae_history: oracle
seeds: 10
out: out/sensing_defenses/lidar/dae.pt
