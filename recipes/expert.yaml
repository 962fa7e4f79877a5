# python recipes/expert.py [key=value ...]
seed: 0
device: cpu
num_envs: 32          # worlds per scenario and policy
scenarios: [2v1, 4v2, 6v2, 8v3]
policies: [expert, random]
threshold: 0.08       # tracking threshold on distance / ring radius
figures: true         # one 3-D trajectory PNG per scenario (world 0, expert)
out_dir: null         # default: runs/expert-all-<time>
env:                  # any AUVTrackingEnv keyword, e.g. env.current_strength=0.5
  max_steps: 400
  compile_physics: false
