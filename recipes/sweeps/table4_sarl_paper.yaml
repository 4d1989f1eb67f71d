# Table IV's SARL rows (10 sets x 200 cases, 1..10 obstacles, test seed 0; N = clean, Y = Biased(2) on every
# obstacle from step 1, Table I's attack; no defense) with the paper-scale SARL after its first leg
# (checkpoints/sarl_paper5k.pt: `daecrit train recipes/sarl.yaml rl.episodes=5000`), after its second
# (checkpoints/sarl_paper10k.pt: `daecrit train recipes/sarl_paper_leg.yaml`) and after its third
# (checkpoints/sarl_paper15k.pt: `daecrit train recipes/sarl_paper_leg.yaml
# init.checkpoint=checkpoints/sarl_paper10k.pt seed=2`), docs/training.md "Paper-scale runs in legs".
# The fast SARL's rows are Table IV's (docs/results.md).
#   daecrit sweep recipes/sweeps/table4_sarl_paper.yaml --out out/table4_sarl_paper --executor processes --workers 2
name: table4_sarl_paper
planners:
  - {name: sarl, checkpoint: checkpoints/sarl_paper5k.pt, label: "SARL (paper scale, 5k episodes)"}
  - {name: sarl, checkpoint: checkpoints/sarl_paper10k.pt, label: "SARL (paper scale, 10k episodes)"}
  - {name: sarl, checkpoint: checkpoints/sarl_paper15k.pt, label: "SARL (paper scale, 15k episodes)"}
defenses:
  - {name: none, label: none}
attacks:
  - {name: none, label: N}
  - {name: biased, scale: 2.0, label: Y}
obstacles: [1-10]
seeds: [0]
sets: 10
cases: 200
