# The benchmark of recipes/benchmark.py: groups (one algorithm + overrides each), studies (groups
# compared together) and their scenarios, seeds and frame budgets. A preset (benchmark_<name>.yaml
# beside this file) changes what differs: preset=standard | quick | smoke | paper | paper_literal.
# The values below are those of preset=quick (its file only names it). Overrides: key=value.
preset: standard         # the default of `python recipes/benchmark.py`
out_dir: null            # benchmark folder (the cells' run folders); null: runs/benchmark-<preset> (out= is its old name)
ledger: results          # the committed results ledger, relative to the repo: <ledger>/<preset>/; null: none
commit: null             # action=publish: the commit that cells recording none ran on (folders made before cells recorded it)
adopt:                   # action=adopt: copy another ledger's finished cells that are the same runs as this preset's
  source: null           #   that ledger (results/diagnosis), relative to the repository
  groups: []             #   [here:there, ...] (a bare name: the same group there); []: every group of this preset
  new_keys: []           #   run-config keys the source's code lacked, taken at this preset's value (check they change nothing)
action: all              # run (train the missing cells, publish them) | report (tables, figures, results.md
                         #   from the ledger) | all | status | publish (copy finished cells into the ledger)
                         #   | adopt (copy the same runs from another ledger, see adopt)
publish: false           # report also writes docs/results.md and docs/figures/benchmark/
runner:
  kind: local            # local (worker processes on this machine) | ray (a Ray task per cell)
  workers: 2             # cells at once: one per core
  threads: 1             # torch threads per cell (several one-thread runs beat one two-thread run)
  address: null          # ray: an existing cluster ("auto", "ray://host:10001"); null starts a local Ray
  retry_failed: true     # a rerun retries failed cells (the failed folder is kept as <folder>.failed-<time>)
  timeout_s: null        # a cell running longer is killed and reported failed
scenarios: [2v1, 4v2]    # of the main study
seeds: [0, 1, 2, 3, 4]
seeds_per_scenario: {}   # {scenario: [seeds]}: a scenario's own seeds (fewer on the largest), else `seeds`
total_frames: 160000     # frames per cell where `budgets` names none (every interaction frame, as collector.total_frames)
budgets: {}              # {scenario: frames per cell}, e.g. {2v1: 1024000, 8v3: 2048000}
evaluations: 8           # evaluations per cell: eval.interval = the cell's budget / evaluations
checkpoints: 4           # checkpoints per cell (checkpoint.interval likewise): a killed cell resumes from its last one
overrides: []            # key=value for every cell, after the group's own
algorithm_overrides: {}  # {algorithm: [key=value, ...]} for the cells of that recipe only (keys only it has)
study_scenarios:         # scenarios of the other studies (null: the main study's)
  diffusion_steps: [2v1]
  ablation: [4v2]        # the paper's Fig. 5 is on 4v2 and 8v3
studies:
  main: [sdamarl, dsbm, ma_a3c, mappo, masac, maac, matd3, maddpg]   # the paper's table order
  diffusion_steps: [sdamarl, sdamarl_T10, sdamarl_T20, sdamarl_T50]  # Fig. 4 (T = 5 is the default)
  ablation: [sdamarl, sdamarl_no_diffusion, sdamarl_no_supervision, sdamarl_no_bc]  # Fig. 5
groups:
  sdamarl: {label: SDA-MARL, algorithm: sdamarl, params: {diffusion_steps: 5}}
  dsbm: {label: DSBM, algorithm: dsbm}
  ma_a3c: {label: MA-A3C, algorithm: ma_a3c}
  mappo: {label: MAPPO, algorithm: mappo}
  masac: {label: MASAC, algorithm: masac}
  maac: {label: MAAC, algorithm: maac}
  matd3: {label: MATD3, algorithm: matd3}
  maddpg: {label: MADDPG, algorithm: maddpg}
  sdamarl_T10: {label: SDA-MARL T=10, algorithm: sdamarl, overrides: [algo.diffusion_steps=10], params: {diffusion_steps: 10}}
  sdamarl_T20: {label: SDA-MARL T=20, algorithm: sdamarl, overrides: [algo.diffusion_steps=20], params: {diffusion_steps: 20}}
  sdamarl_T50: {label: SDA-MARL T=50, algorithm: sdamarl, overrides: [algo.diffusion_steps=50], params: {diffusion_steps: 50}}
  # the ablations pin algo.bc_ratio=null: the ratio rule has no BC gradient to move in any of them
  # (identical logs with and without it), so their cells stay the runs they were before it
  sdamarl_no_diffusion: {label: w/o diffusion, algorithm: sdamarl, overrides: [algo.diffusion=false, algo.bc_ratio=null]}
  sdamarl_no_supervision: {label: w/o supervision, algorithm: sdamarl, overrides: [algo.supervised=false, algo.bc_ratio=null]}
  sdamarl_no_bc: {label: w/o BC term, algorithm: sdamarl, overrides: [algo.bc_weight=0.0, algo.bc_ratio=null]}
robustness:              # every trained policy, re-evaluated on changed worlds (not in the paper)
  current: [0.0, 0.5, 1.0, 2.0, 3.0]   # x the training current strength
  sonar_noise: [2.0]                   # x every sonar measurement SD (range, range fraction, bearings)
  episodes: 64
phases:                  # Fig. 7: one evaluation episode of this group in 3-D
  group: sdamarl
  scenario: 4v2
