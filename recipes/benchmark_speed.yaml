# preset=speed: what the speed path of issue 38 does to learning (docs/performance.md, "bf16" and
# "Cells"): MATD3 and SDA-MARL on 2v1 at the confirmation's budget (480 k frames), fp32 and bf16
# autocast (precision=bf16), on tuning seeds 0-2 (a choice of default is made from them). Each group
# at its recipe's defaults otherwise. Cells run two side by side, one thread each.
#   python recipes/benchmark.py preset=speed
preset: speed
scenarios: [2v1]
seeds: [0, 1, 2]
total_frames: 480000
budgets: {2v1: 480000}
evaluations: 8
checkpoints: 4
study_scenarios:
  diffusion_steps: []
  ablation: []
studies:
  main: [matd3, matd3_bf16, sdamarl, sdamarl_bf16]   # each fp32 cell beside its bf16 twin
  diffusion_steps: []
  ablation: []
groups:
  matd3_bf16: {label: 'MATD3, bf16', algorithm: matd3, overrides: [precision=bf16]}
  sdamarl_bf16: {label: 'SDA-MARL, bf16', algorithm: sdamarl, overrides: [precision=bf16], params: {diffusion_steps: 5}}
