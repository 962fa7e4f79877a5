# preset=standard (the default): all eight algorithms on all four scenarios, five seeds, each
# scenario at its own budget; the diffusion-step sweep and the three ablations on 2v1 and 4v2.
# PROVISIONAL budgets: chosen before the learning curves were measured (issue 19); they stand
# until docs/benchmark.md has the measured curves and the budgets chosen from them.
# Cutting cost: seeds first, on the largest scenarios (seeds_per_scenario: {8v3: [0, 1, 2]}),
# before scenarios.
preset: standard
scenarios: [2v1, 4v2, 6v2, 8v3]
total_frames: 1024000    # where `budgets` names none
budgets:                 # frames per cell (provisional, see above)
  2v1: 1024000
  4v2: 1536000
  6v2: 2048000
  8v3: 2048000
evaluations: 20          # 51 200 frames apart on 2v1, 102 400 on 6v2 and 8v3
checkpoints: 8
study_scenarios:
  diffusion_steps: [2v1, 4v2]
  ablation: [2v1, 4v2]
