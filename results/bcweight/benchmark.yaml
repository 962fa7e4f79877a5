preset: bcweight
scenarios:
- 4v2
- 2v1
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
seeds_per_scenario: {}
total_frames: 480000
budgets:
  2v1: 480000
  4v2: 768000
evaluations: 8
checkpoints: 4
overrides: []
algorithm_overrides: {}
study_scenarios:
  diffusion_steps: []
  ablation: []
studies:
  main:
  - sdamarl
  - sdamarl_no_bc
  - sdamarl_bc_half
  - sdamarl_bc_ratio
  - sdamarl_rerun
  - sdamarl_bc_ratio_rerun
  diffusion_steps: []
  ablation: []
groups:
  sdamarl:
    label: SDA-MARL, λ = 0.1 (the earlier default)
    algorithm: sdamarl
    params:
      diffusion_steps: 5
    overrides:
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
    - algo.bc_weight=0.0
    - algo.bc_ratio=null
  sdamarl_bc_half:
    label: BC weight 0.05 (half)
    algorithm: sdamarl
    overrides:
    - algo.bc_weight=0.05
    - algo.bc_ratio=null
  sdamarl_bc_ratio:
    label: BC weight for ratio 0.33 (the default)
    algorithm: sdamarl
    overrides:
    - algo.bc_ratio=0.33
  sdamarl_rerun:
    label: λ = 0.1, rerun beside the arms
    algorithm: sdamarl
    overrides:
    - algo.bc_ratio=null
  sdamarl_bc_ratio_rerun:
    label: the default, rerun beside the later ablations
    algorithm: sdamarl
    overrides:
    - algo.bc_ratio=0.33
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
