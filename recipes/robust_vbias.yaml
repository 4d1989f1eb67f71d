# The robust tracker's table with the velocity bias in the filter state (docs/robust-estimator.md, design
# item 13): the fit of recipes/robust.yaml, but for a preset with a per-episode velocity bias (radar) the
# filter carries the bias b in x = (p, v, b) instead of folding it into sigma_vel, so its innovations are
# consistent and the fitted gate stays at the chi-square point. Presets without a bias get the same row as
# checkpoints/robust.pt. Use it with --defense robust --defense-checkpoint checkpoints/robust_vbias.pt.
stage: dae
name: robust_vbias
model: robust
velocity_bias_state: true
out: checkpoints/robust_vbias.pt
