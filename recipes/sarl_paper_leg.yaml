# Paper-scale SARL after its first leg (docs/training.md "Paper-scale runs in legs"): 5,000 more RL episodes
# of recipes/sarl.yaml from the previous leg's weights. Leg 1 is `daecrit train recipes/sarl.yaml
# rl.episodes=5000` (imitation and episodes 1..5,000 exactly as the recipe says; shipped as
# checkpoints/sarl_paper5k.pt). Leg k (k = 2..6) is
#   daecrit train recipes/sarl_paper_leg.yaml init.checkpoint=checkpoints/sarl_paper{5(k-1)}k.pt seed={k-1}
# shipped as checkpoints/sarl_paper{5k}k.pt. Exploration is past its decay (0.1 throughout); the update
# ratio (100 batches of 100 per episode), the dropped timeouts and the rest are Algorithm 1's. Deviations
# from one 30k run: the replay memory, the SGD momentum and the target copy restart at each leg boundary,
# and each leg's episode stream has its own seed so that no training case repeats.
name: sarl_paper_leg
net: sarl
seed: 1
env: {obstacles: [1, 10], batch: 32}
init: {checkpoint: checkpoints/sarl_paper5k.pt}
imitation: {episodes: 0}
rl: {episodes: 5000, eps_start: 0.1, eps_end: 0.1}
