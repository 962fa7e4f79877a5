# preset=tuning: the equal tuning sweep of issue 19 (docs/benchmark.md, "Equal tuning"). Every
# algorithm gets the same five configurations on 2v1, 2 seeds, at the standard preset's 2v1 budget,
# evaluations and checkpoints (so its default cells are the standard preset's): its defaults, every
# learning rate x1/3 and x3 (algo.lr_scale), and its update ratio halved and doubled (one factor at a
# time, not crossed: 5 configurations, not 9). The update ratio is each family's own knob:
# off-policy algo.updates_per_step (32 per 1 024 frames by default), MAPPO algo.epochs (10), MA-A3C
# algo.minibatches (updates per arriving fragment: 1 by default, which cannot be halved, so 8 and 64;
# 64 matches A3C's updates per frame, docs/algorithms.md). Each algorithm is then benchmarked at the
# configuration with its best mean score here. 80 cells (the 16 default ones shared with standard).
# PROVISIONAL budget: the standard preset's 2v1 budget, until its learning curves confirm it.
#   python recipes/benchmark.py preset=tuning
preset: tuning
scenarios: [2v1]
seeds: [0, 1]
total_frames: 1024000
budgets: {2v1: 1024000}
evaluations: 20
checkpoints: 8
study_scenarios:
  diffusion_steps: []
  ablation: []
studies:
  main: [sdamarl, sdamarl_lr_third, sdamarl_lr_x3, sdamarl_ratio_lo, sdamarl_ratio_hi, dsbm,
         dsbm_lr_third, dsbm_lr_x3, dsbm_ratio_lo, dsbm_ratio_hi, ma_a3c, ma_a3c_lr_third,
         ma_a3c_lr_x3, ma_a3c_ratio_lo, ma_a3c_ratio_hi, mappo, mappo_lr_third, mappo_lr_x3,
         mappo_ratio_lo, mappo_ratio_hi, masac, masac_lr_third, masac_lr_x3, masac_ratio_lo,
         masac_ratio_hi, maac, maac_lr_third, maac_lr_x3, maac_ratio_lo, maac_ratio_hi, matd3,
         matd3_lr_third, matd3_lr_x3, matd3_ratio_lo, matd3_ratio_hi, maddpg, maddpg_lr_third,
         maddpg_lr_x3, maddpg_ratio_lo, maddpg_ratio_hi]
  diffusion_steps: []
  ablation: []
groups:
  sdamarl_lr_third: {label: 'SDA-MARL, lr ÷3', algorithm: sdamarl, overrides: [algo.lr_scale=0.3333]}
  sdamarl_lr_x3: {label: 'SDA-MARL, lr ×3', algorithm: sdamarl, overrides: [algo.lr_scale=3.0]}
  sdamarl_ratio_lo: {label: 'SDA-MARL, 16 updates per 1 024 frames', algorithm: sdamarl, overrides: [algo.updates_per_step=16]}
  sdamarl_ratio_hi: {label: 'SDA-MARL, 64 updates per 1 024 frames', algorithm: sdamarl, overrides: [algo.updates_per_step=64]}
  dsbm_lr_third: {label: 'DSBM, lr ÷3', algorithm: dsbm, overrides: [algo.lr_scale=0.3333]}
  dsbm_lr_x3: {label: 'DSBM, lr ×3', algorithm: dsbm, overrides: [algo.lr_scale=3.0]}
  dsbm_ratio_lo: {label: 'DSBM, 16 updates per 1 024 frames', algorithm: dsbm, overrides: [algo.updates_per_step=16]}
  dsbm_ratio_hi: {label: 'DSBM, 64 updates per 1 024 frames', algorithm: dsbm, overrides: [algo.updates_per_step=64]}
  ma_a3c_lr_third: {label: 'MA-A3C, lr ÷3', algorithm: ma_a3c, overrides: [algo.lr_scale=0.3333]}
  ma_a3c_lr_x3: {label: 'MA-A3C, lr ×3', algorithm: ma_a3c, overrides: [algo.lr_scale=3.0]}
  ma_a3c_ratio_lo: {label: 'MA-A3C, 8 updates per fragment', algorithm: ma_a3c, overrides: [algo.minibatches=8]}
  ma_a3c_ratio_hi: {label: 'MA-A3C, 64 updates per fragment', algorithm: ma_a3c, overrides: [algo.minibatches=64]}
  mappo_lr_third: {label: 'MAPPO, lr ÷3', algorithm: mappo, overrides: [algo.lr_scale=0.3333]}
  mappo_lr_x3: {label: 'MAPPO, lr ×3', algorithm: mappo, overrides: [algo.lr_scale=3.0]}
  mappo_ratio_lo: {label: 'MAPPO, 5 epochs per batch', algorithm: mappo, overrides: [algo.epochs=5]}
  mappo_ratio_hi: {label: 'MAPPO, 20 epochs per batch', algorithm: mappo, overrides: [algo.epochs=20]}
  masac_lr_third: {label: 'MASAC, lr ÷3', algorithm: masac, overrides: [algo.lr_scale=0.3333]}
  masac_lr_x3: {label: 'MASAC, lr ×3', algorithm: masac, overrides: [algo.lr_scale=3.0]}
  masac_ratio_lo: {label: 'MASAC, 16 updates per 1 024 frames', algorithm: masac, overrides: [algo.updates_per_step=16]}
  masac_ratio_hi: {label: 'MASAC, 64 updates per 1 024 frames', algorithm: masac, overrides: [algo.updates_per_step=64]}
  maac_lr_third: {label: 'MAAC, lr ÷3', algorithm: maac, overrides: [algo.lr_scale=0.3333]}
  maac_lr_x3: {label: 'MAAC, lr ×3', algorithm: maac, overrides: [algo.lr_scale=3.0]}
  maac_ratio_lo: {label: 'MAAC, 16 updates per 1 024 frames', algorithm: maac, overrides: [algo.updates_per_step=16]}
  maac_ratio_hi: {label: 'MAAC, 64 updates per 1 024 frames', algorithm: maac, overrides: [algo.updates_per_step=64]}
  matd3_lr_third: {label: 'MATD3, lr ÷3', algorithm: matd3, overrides: [algo.lr_scale=0.3333]}
  matd3_lr_x3: {label: 'MATD3, lr ×3', algorithm: matd3, overrides: [algo.lr_scale=3.0]}
  matd3_ratio_lo: {label: 'MATD3, 16 updates per 1 024 frames', algorithm: matd3, overrides: [algo.updates_per_step=16]}
  matd3_ratio_hi: {label: 'MATD3, 64 updates per 1 024 frames', algorithm: matd3, overrides: [algo.updates_per_step=64]}
  maddpg_lr_third: {label: 'MADDPG, lr ÷3', algorithm: maddpg, overrides: [algo.lr_scale=0.3333]}
  maddpg_lr_x3: {label: 'MADDPG, lr ×3', algorithm: maddpg, overrides: [algo.lr_scale=3.0]}
  maddpg_ratio_lo: {label: 'MADDPG, 16 updates per 1 024 frames', algorithm: maddpg, overrides: [algo.updates_per_step=16]}
  maddpg_ratio_hi: {label: 'MADDPG, 64 updates per 1 024 frames', algorithm: maddpg, overrides: [algo.updates_per_step=64]}
