preset: diagnosis
scenarios:
- 2v1
seeds:
- 0
- 1
- 2
seeds_per_scenario: {}
total_frames: 480000
budgets: {}
evaluations: 8
checkpoints: 4
overrides: []
algorithm_overrides: {}
study_scenarios:
  diffusion_steps:
  - 2v1
  ablation:
  - 4v2
studies:
  main:
  - sdamarl
  - sdamarl_no_bc
  - sdamarl_qfilter
  - sdamarl_stored
  - sdamarl_stored_qfilter
  - sdamarl_ema_h100
  - sdamarl_twin
  - sdamarl_matd3_base
  - sdamarl_harvest_extra
  - sdamarl_hold
  - maddpg
  - matd3
  - sdamarl_stored_twin
  - sdamarl_stored_twin_no_bc
  - sdamarl_stored_twin_no_supervision
  - sdamarl_critic_interaction
  - sdamarl_no_bc_critic_interaction
  - sdamarl_harvest_all
  - sdamarl_critic_interaction_td
  - sdamarl_no_bc_critic_interaction_td
  - sdamarl_diffusion_mixed
  - sdamarl_hold_twin
  - sdamarl_hold_mixed
  - sdamarl_stored_twin_rerun
  diffusion_steps: []
  ablation: []
groups:
  sdamarl:
    label: SDA-MARL (earlier default)
    algorithm: sdamarl
    params:
      diffusion_steps: 5
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - algo.bc_ratio=null
  dsbm:
    label: DSBM
    algorithm: dsbm
  ma_a3c:
    label: MA-A3C
    algorithm: ma_a3c
  mappo:
    label: MAPPO
    algorithm: mappo
  masac:
    label: MASAC
    algorithm: masac
  maac:
    label: MAAC
    algorithm: maac
  matd3:
    label: MATD3
    algorithm: matd3
  maddpg:
    label: MADDPG
    algorithm: maddpg
  sdamarl_T10:
    label: SDA-MARL T=10
    algorithm: sdamarl
    overrides:
    - algo.diffusion_steps=10
    params:
      diffusion_steps: 10
  sdamarl_T20:
    label: SDA-MARL T=20
    algorithm: sdamarl
    overrides:
    - algo.diffusion_steps=20
    params:
      diffusion_steps: 20
  sdamarl_T50:
    label: SDA-MARL T=50
    algorithm: sdamarl
    overrides:
    - algo.diffusion_steps=50
    params:
      diffusion_steps: 50
  sdamarl_no_diffusion:
    label: w/o diffusion
    algorithm: sdamarl
    overrides:
    - algo.diffusion=false
    - algo.bc_ratio=null
  sdamarl_no_supervision:
    label: w/o supervision
    algorithm: sdamarl
    overrides:
    - algo.supervised=false
    - algo.bc_ratio=null
  sdamarl_no_bc:
    label: w/o BC term
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - algo.bc_weight=0.0
    - algo.bc_ratio=null
  sdamarl_qfilter:
    label: BC Q-filter
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - algo.bc_filter=true
    - algo.bc_ratio=null
  sdamarl_stored:
    label: BC to stored source-1 actions
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=stored
    - algo.bc_ratio=null
  sdamarl_stored_qfilter:
    label: stored + Q-filter
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=stored
    - algo.bc_filter=true
    - algo.bc_ratio=null
  sdamarl_ema_h100:
    label: EMA horizon 100
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - algo.ema_horizon=100.0
    - algo.bc_ratio=null
  sdamarl_twin:
    label: base twin (line 15)
    algorithm: sdamarl
    overrides:
    - algo.bc_target=diffusion
    - algo.base=twin
    - algo.bc_ratio=null
  sdamarl_matd3_base:
    label: base MATD3
    algorithm: sdamarl
    overrides:
    - algo.bc_target=diffusion
    - algo.base=matd3
    - algo.bc_ratio=null
  sdamarl_harvest_extra:
    label: harvest beyond the budget
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - harvest.in_budget=false
    - algo.bc_ratio=null
  sdamarl_stored_twin:
    label: stored + twin base (the new default)
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.bc_ratio=null
  sdamarl_hold:
    label: labels accept holding
    algorithm: sdamarl
    overrides:
    - algo.base=maddpg
    - algo.bc_target=diffusion
    - labels.hold=true
    - algo.bc_ratio=null
  sdamarl_stored_twin_no_bc:
    label: new default w/o BC term
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.bc_weight=0.0
    - algo.bc_ratio=null
  sdamarl_stored_twin_no_supervision:
    label: new default w/o supervision
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.supervised=false
    - algo.bc_ratio=null
  sdamarl_critic_interaction:
    label: new default, critic on source 0
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.critic_batch=interaction
    - algo.bc_ratio=null
  sdamarl_no_bc_critic_interaction:
    label: new default w/o BC term, critic on source 0
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.bc_weight=0.0
    - algo.critic_batch=interaction
    - algo.bc_ratio=null
  sdamarl_critic_interaction_td:
    label: new default, critic on source 0, priorities kept
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.critic_batch=interaction
    - algo.actor_batch_priorities=true
    - algo.bc_ratio=null
  sdamarl_no_bc_critic_interaction_td:
    label: new default w/o BC term, critic on source 0, priorities kept
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.bc_weight=0.0
    - algo.critic_batch=interaction
    - algo.actor_batch_priorities=true
    - algo.bc_ratio=null
  sdamarl_harvest_all:
    label: new default, every harvest step in source 0
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - harvest.store=all
    - algo.bc_ratio=null
  sdamarl_diffusion_mixed:
    label: new default, diffusion agents on the replay
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.diffusion_batch=mixed
    - algo.bc_ratio=null
  sdamarl_hold_twin:
    label: new default, labels accept holding
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - labels.hold=true
    - algo.bc_ratio=null
  sdamarl_hold_mixed:
    label: new default, labels accept holding, diffusion agents on the replay
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - labels.hold=true
    - algo.diffusion_batch=mixed
    - algo.bc_ratio=null
  sdamarl_stored_twin_rerun:
    label: stored + twin base, rerun beside the later arms
    algorithm: sdamarl
    overrides:
    - algo.bc_target=stored
    - algo.base=twin
    - algo.bc_ratio=null
robustness:
  current:
  - 0.0
  - 0.5
  - 1.0
  - 2.0
  - 3.0
  sonar_noise:
  - 2.0
  episodes: 64
phases:
  group: sdamarl
  scenario: 4v2
