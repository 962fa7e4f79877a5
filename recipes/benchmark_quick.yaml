# preset=quick: all eight algorithms on 2v1 and 4v2, five seeds, 160 k frames per cell, the
# diffusion-step sweep on 2v1 and the ablation on 4v2: 110 cells, ~6 h on 2 cores with one worker
# per core (resumable). What it measures is early learning: at 160 k frames every 2v1 curve is still
# rising and most 4v2 policies sit at the learning floor (docs/benchmark.md), so its rankings are
# not those of trained policies. The cheap check; preset=standard is the benchmark.
preset: quick
