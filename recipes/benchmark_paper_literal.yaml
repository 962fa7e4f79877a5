# preset=paper_literal: preset=paper (merged first: a preset <name>_<variant> extends preset <name>)
# with Table 1's update schedule taken literally: one update of batch 256 per 400 frames, 4 000
# updates in the 1.6 M frames of a cell. What it measured (issue 19): MATD3 on 2v1, one seed,
# 1.6 M frames (7 min on one core) ended at 3.1 % tracking accuracy; in a batched world 4 000
# updates are too few to learn anything. One seed so far: more are still to be measured.
preset: paper_literal
algorithm_overrides:     # after the shared overrides: Table 1's ratio wins over preset=paper's
  sdamarl: [preset=paper, algo.update_interval=400, algo.updates_per_step=1]
  maddpg: [collector.frames_per_batch=4000, network.share_critic=false, algo.update_interval=400,
           algo.updates_per_step=1]
  matd3: [collector.frames_per_batch=4000, network.share_critic=false, algo.update_interval=400,
          algo.updates_per_step=1]
  masac: [collector.frames_per_batch=4000, network.share_critic=false, algo.update_interval=400,
          algo.updates_per_step=1]
  maac: [collector.frames_per_batch=4000, network.share_critic=false, algo.update_interval=400,
         algo.updates_per_step=1]
  dsbm: [collector.frames_per_batch=4000, network.share_critic=false, algo.update_interval=400,
         algo.updates_per_step=1]
