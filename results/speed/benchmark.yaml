preset: speed
scenarios:
- 2v1
seeds:
- 0
- 1
- 2
seeds_per_scenario: {}
total_frames: 480000
budgets:
  2v1: 480000
evaluations: 8
checkpoints: 4
overrides: []
algorithm_overrides: {}
study_scenarios:
  diffusion_steps: []
  ablation: []
studies:
  main:
  - matd3
  - matd3_bf16
  - sdamarl
  - sdamarl_bf16
  diffusion_steps: []
  ablation: []
groups:
  sdamarl:
    label: SDA-MARL
    algorithm: sdamarl
    params:
      diffusion_steps: 5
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
    - algo.bc_weight=0.0
    - algo.bc_ratio=null
  matd3_bf16:
    label: MATD3, bf16
    algorithm: matd3
    overrides:
    - precision=bf16
  sdamarl_bf16:
    label: SDA-MARL, bf16
    algorithm: sdamarl
    overrides:
    - precision=bf16
    params:
      diffusion_steps: 5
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
