# preset=bcweight: is the default's BC term too strong on 4v2? (docs/sdamarl_diagnosis.md, "The BC
# term on 4v2"; issue 18). On 4v2 the confirmation's w/o BC term scores above every seed of the
# default, while on 2v1 the BC term pays 5 points. The instrument says why it might: at the end of
# training the critic's gradient on the actors (diag/grad_norm_q) is 0.4-0.9x as large on 4v2 as on
# 2v1 (0.011-0.025 against 0.027) while the BC gradient is not (0.12-0.14 at lambda = 1 on both), so
# the same lambda = 0.1 pulls about 1.8x as hard against the critic (diag/grad_ratio_bc_q 0.59
# against 0.33, 5 seeds each). The arm that could refute it: lambda = 0.05, which puts the 4v2 ratio
# back at 2v1's (0.1 x 0.33 / 0.59). If it scores no better than the default, the BC term's
# direction costs on 4v2, not its size. The default and w/o BC term at 4v2 are the confirm preset's
# cells (action=adopt: the same resolved configs; the three new keys are defaults that keep the
# older code's behaviour, checked on a 40 k-frame run); the arm is one switch off the default, at
# the confirm preset's 4v2 budget and evaluations, untuned otherwise.
# Two arms test a remedy, each one switch off the default, on 2v1 too (the BC term must keep what
# it pays there): lambda = 0.05 everywhere, and algo.bc_ratio = 0.33, which moves lambda so that
# the ratio is 2v1's end value on any scenario (measured every algo.bc_ratio_interval batches).
# Measured: on 4v2 lambda = 0.05 scores 64.7 +- 0.9 % (3 seeds; w/o BC term 64.8, lambda = 0.1
# 59.1): the size costs there; bc_ratio 65.4 +- 3.1 % (5 seeds, P(better than lambda = 0.1) 0.92
# [0.68, 1.00]). On 2v1 lambda = 0.05 scores 60.1 +- 2.4 % and bc_ratio 61.1 +- 2.3 % (5 seeds):
# below lambda = 0.1's ledger cells (64.9 +- 1.3 %), not told apart from lambda = 0.1 rerun on the
# arms' machine (sdamarl_rerun, 62.2 +- 3.1 %; P 0.40 [0.04, 0.76] for bc_ratio). So bc_ratio =
# 0.33 became the recipe's default (docs/departures.md); the lambda arms pin algo.bc_ratio=null.
#   python recipes/benchmark.py preset=bcweight action=adopt adopt.source=results/confirm \
#       'adopt.groups=[sdamarl,sdamarl_no_bc]' \
#       'adopt.new_keys=[eval.video,eval.video_fps,algo.lr_scale,algo.actor_batch_priorities,harvest.store,algo.critic_batch,algo.bc_ratio,algo.bc_ratio_horizon]'
#   python recipes/benchmark.py preset=bcweight action=run
preset: bcweight
scenarios: [2v1, 4v2]
seeds: [0, 1, 2, 3, 4]
total_frames: 480000
budgets: {2v1: 480000, 4v2: 768000}
evaluations: 8
checkpoints: 4
study_scenarios:
  diffusion_steps: []
  ablation: []
studies:
  main: [sdamarl, sdamarl_no_bc, sdamarl_bc_half, sdamarl_bc_ratio, sdamarl_rerun]
  diffusion_steps: []
  ablation: []
groups:
  # the arms were measured against a fixed lambda = 0.1 (algo.bc_ratio=null, the default until this
  # preset): each pins it, so they stay what they ran as
  sdamarl: {label: 'SDA-MARL, λ = 0.1 (the earlier default)', algorithm: sdamarl, overrides: [algo.bc_ratio=null], params: {diffusion_steps: 5}}
  sdamarl_bc_half: {label: 'BC weight 0.05 (half)', algorithm: sdamarl, overrides: [algo.bc_weight=0.05, algo.bc_ratio=null]}
  sdamarl_bc_ratio: {label: 'BC weight for ratio 0.33 (the default)', algorithm: sdamarl, overrides: [algo.bc_ratio=0.33]}
  # the lambda = 0.1 default, run again on the machine of the arms: the adopted default's cells ran in
  # other sessions and a cell repeats bit for bit only on one platform (docs/benchmark.md)
  sdamarl_rerun: {label: 'λ = 0.1, rerun beside the arms', algorithm: sdamarl, overrides: [algo.bc_ratio=null]}
  # the default (sdamarl_bc_ratio's config), rerun on 4v2 on the platform where the confirmation's
  # ablation seeds 3-4 and DSBM ran: the default's own cells ran on an earlier one, and a cell repeats
  # bit for bit only on one platform. Not in studies.main (no 2v1 cells); its cells:
  #   python recipes/benchmark.py preset=bcweight 'scenarios=[4v2]' 'studies.main=[sdamarl_bc_ratio_rerun]'
  sdamarl_bc_ratio_rerun: {label: 'the default, rerun beside the later ablations', algorithm: sdamarl, overrides: [algo.bc_ratio=0.33]}
