# preset=confirm: the confirmation of SDA-MARL's default (issue 18, docs/sdamarl_diagnosis.md) on 5
# seeds: the default against MATD3, MADDPG and DSBM, and its three ablations (C6), on 2v1 at the
# factorial's budget and on 4v2 at a budget where MATD3 has learned. Every group at its recipe's
# defaults (no tuning). The 2v1 cells of SDA-MARL, MATD3 and MADDPG on seeds 0-2 are the factorial's
# (results/diagnosis), copied with action=adopt (docs/benchmark.md): the same resolved configs.
# The 4v2 budget is where MATD3 has learned on its measured 4v2 curve (docs/benchmark.md, "Budgets
# from learning curves"): in the standard preset's 1 536 k-frame run (seed 0) MATD3 reaches 69.9 % at
# 768 k frames, within a point of its final 69.1 %. One seed so far: its seeds 1-2 check it.
#   python recipes/benchmark.py preset=confirm
preset: confirm
scenarios: [2v1, 4v2]
seeds: [0, 1, 2, 3, 4]
total_frames: 480000
budgets: {2v1: 480000, 4v2: 768000}
evaluations: 8
checkpoints: 4
study_scenarios:
  diffusion_steps: []
  ablation: [2v1, 4v2]
studies:
  main: [sdamarl, matd3, maddpg, dsbm]
  diffusion_steps: []
  ablation: [sdamarl, sdamarl_no_diffusion, sdamarl_no_supervision, sdamarl_no_bc]
