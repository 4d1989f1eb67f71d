# Refit the SSR model on ORCA data sensed with the 'radar' preset (docs/sensing-defenses.md):
# p_t = A p_{t-1} + B v_{t-1} + c from the received history to the true p_t; the paper's 138,500
# training samples (training seed 0, validation seed 1) as recipes/ssr.yaml.
stage: dae
name: ssr_radar
model: ssr
sensing: radar
out: out/sensing_defenses/radar/ssr.pt
