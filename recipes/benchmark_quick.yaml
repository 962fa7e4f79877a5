# preset=quick (the default): all eight algorithms on 2v1 and 4v2, five seeds, 160 k frames per cell,
# the diffusion-step sweep on 2v1 and the ablation on 4v2: ~110 cells, hours on 2 cores with one
# worker per core (resumable: rerun the same command after an interruption).
preset: quick
