# preset=diagnosis: the SDA-MARL factorial of docs/sdamarl_diagnosis.md (issue 18). 2v1 at 480 k
# frames, 3 seeds; the default SDA-MARL, each variant alone (one switch each), MADDPG and MATD3 on
# the same seeds, all at their recipe defaults (no arm is tuned). The combination (stored-action BC
# on the twin base: the best BC switch and the best base of seed 0) was added after the single
# switches' seed 0; seeds 1-2 ran the default, w/o BC, stored, twin, the combination, MADDPG and
# MATD3 first (studies.main and seeds given on the command line; the other arms' seeds 1-2 follow).
# The follow-up (the last five arms, off the new default): what the labelled source-1 rows do to the
# normal agents' critic, against what the BC term gains (docs/sdamarl_diagnosis.md, "What the
# labelled rows cost"). The new default's w/o BC term and w/o supervision are the confirm preset's
# cells (action=adopt); the two algo.critic_batch=interaction arms keep source 1 out of the critic's
# TD loss, with and without the BC term; sdamarl_harvest_all gives the critic every harvest step as
# source 0 (unselected) while the BC term clones the labelled ones (harvest.store=all).
# sdamarl_diffusion_mixed (added after them): the diffusion agents learn from the replay, as without
# supervision, while the labels still choose source 1 for the BC rows (algo.diffusion_batch=mixed).
# Its harvest tracked better but Algorithm 1 labelled few of its steps, so the last two arms label
# holding steps valid too (labels.hold=true), with the diffusion agents on source 1 and on the replay.
# sdamarl_stored_twin_rerun: their reference's config again, on the machine those three arms ran on.
#   python recipes/benchmark.py preset=diagnosis out_dir=runs/benchmark-diagnosis
preset: diagnosis
scenarios: [2v1]
seeds: [0, 1, 2]
total_frames: 480000
evaluations: 8
checkpoints: 4
studies:
  main: [sdamarl, sdamarl_no_bc, sdamarl_qfilter, sdamarl_stored, sdamarl_stored_qfilter,
         sdamarl_ema_h100, sdamarl_twin, sdamarl_matd3_base, sdamarl_harvest_extra, sdamarl_hold,
         maddpg, matd3, sdamarl_stored_twin,
         sdamarl_stored_twin_no_bc, sdamarl_stored_twin_no_supervision, sdamarl_critic_interaction,
         sdamarl_no_bc_critic_interaction, sdamarl_harvest_all, sdamarl_critic_interaction_td,
         sdamarl_no_bc_critic_interaction_td, sdamarl_diffusion_mixed,
         sdamarl_hold_twin, sdamarl_hold_mixed, sdamarl_stored_twin_rerun]
  diffusion_steps: []
  ablation: []
# Every SDA-MARL arm pins the defaults it was measured against (algo.base=maddpg,
# algo.bc_target=diffusion: the recipe's defaults until this factorial changed them to its
# combination arm; algo.bc_ratio=null: a fixed lambda, the default until preset=bcweight), so the
# arms stay what they ran as.
groups:
  sdamarl: {label: SDA-MARL (earlier default), algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, algo.bc_ratio=null], params: {diffusion_steps: 5}}
  sdamarl_no_bc: {label: w/o BC term, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, algo.bc_weight=0.0, algo.bc_ratio=null]}
  sdamarl_qfilter: {label: BC Q-filter, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, algo.bc_filter=true, algo.bc_ratio=null]}
  sdamarl_stored: {label: BC to stored source-1 actions, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=stored, algo.bc_ratio=null]}
  sdamarl_stored_qfilter: {label: stored + Q-filter, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=stored, algo.bc_filter=true, algo.bc_ratio=null]}
  sdamarl_ema_h100: {label: EMA horizon 100, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, algo.ema_horizon=100.0, algo.bc_ratio=null]}
  sdamarl_twin: {label: base twin (line 15), algorithm: sdamarl, overrides: [algo.bc_target=diffusion, algo.base=twin, algo.bc_ratio=null]}
  sdamarl_matd3_base: {label: base MATD3, algorithm: sdamarl, overrides: [algo.bc_target=diffusion, algo.base=matd3, algo.bc_ratio=null]}
  sdamarl_harvest_extra: {label: harvest beyond the budget, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, harvest.in_budget=false, algo.bc_ratio=null]}
  sdamarl_stored_twin: {label: stored + twin base (the new default), algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.bc_ratio=null]}
  sdamarl_hold: {label: labels accept holding, algorithm: sdamarl, overrides: [algo.base=maddpg, algo.bc_target=diffusion, labels.hold=true, algo.bc_ratio=null]}
  sdamarl_stored_twin_no_bc: {label: new default w/o BC term, algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.bc_weight=0.0, algo.bc_ratio=null]}
  sdamarl_stored_twin_no_supervision: {label: new default w/o supervision, algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.supervised=false, algo.bc_ratio=null]}
  sdamarl_critic_interaction: {label: 'new default, critic on source 0', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.critic_batch=interaction, algo.bc_ratio=null]}
  sdamarl_no_bc_critic_interaction: {label: 'new default w/o BC term, critic on source 0', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.bc_weight=0.0, algo.critic_batch=interaction, algo.bc_ratio=null]}
  sdamarl_critic_interaction_td: {label: 'new default, critic on source 0, priorities kept', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.critic_batch=interaction, algo.actor_batch_priorities=true, algo.bc_ratio=null]}
  sdamarl_no_bc_critic_interaction_td: {label: 'new default w/o BC term, critic on source 0, priorities kept', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.bc_weight=0.0, algo.critic_batch=interaction, algo.actor_batch_priorities=true, algo.bc_ratio=null]}
  sdamarl_harvest_all: {label: 'new default, every harvest step in source 0', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, harvest.store=all, algo.bc_ratio=null]}
  sdamarl_diffusion_mixed: {label: 'new default, diffusion agents on the replay', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.diffusion_batch=mixed, algo.bc_ratio=null]}
  sdamarl_hold_twin: {label: 'new default, labels accept holding', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, labels.hold=true, algo.bc_ratio=null]}
  sdamarl_hold_mixed: {label: 'new default, labels accept holding, diffusion agents on the replay', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, labels.hold=true, algo.diffusion_batch=mixed, algo.bc_ratio=null]}
  sdamarl_stored_twin_rerun: {label: 'stored + twin base, rerun beside the later arms', algorithm: sdamarl, overrides: [algo.bc_target=stored, algo.base=twin, algo.bc_ratio=null]}
