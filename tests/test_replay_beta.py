"""The prioritised replay's importance-weight exponent β as an off-policy algorithm anneals it
(:meth:`OffPolicyAlgorithm.store`): linear from ``replay.beta`` to ``replay.beta_end`` over
``collector.total_frames`` of the frame counter, then held there; both partitions' samplers."""

from __future__ import annotations

import pytest
from recipe_runs import TINY, build_algorithm

from sdamarl.loop import Run, configure


def _betas(rb) -> list[float]:
    """β of each partition's sampler (source 0, source 1)."""
    return [b.sampler.beta for b in rb._buffers]


def test_the_loop_anneals_beta_from_0_4_to_1_over_the_budget_and_holds_it_there():
    # 40 frames a batch, 160 frames in all; the defaults' β from 0.4 to 1.0. No update is due
    # (algo.min_buffer above the 200 transitions stored), only the storage runs.
    cfg = configure("maddpg", [*TINY, "collector.total_frames=160", "algo.min_buffer=1000"])
    run = Run(cfg, evaluation=False)
    assert (cfg.replay.beta, cfg.replay.beta_end, cfg.collector.frames_per_batch) == (0.4, 1.0, 40)
    assert _betas(run.rb) == [0.4, 0.4]  # the start, before anything is stored
    # after batch k the counter is 40 k frames: β = 0.4 + 0.6 × min(1, 40 k / 160)
    expected = [0.55, 0.70, 0.85, 1.0, 1.0]
    for k, beta in enumerate(expected, start=1):
        run.round()
        assert run.counters["frames"] == 40 * k
        assert _betas(run.rb) == [pytest.approx(beta, abs=1e-12)] * 2, k
    assert run.rb.beta == 1.0  # clamped at the end of the budget, not beyond 1
    assert len(run.rb) == 200 and not any(o.state for o in run.learner.optimisers.values())  # no update


@pytest.mark.parametrize(("frames", "beta"), [(0, 0.2), (250, 0.35), (500, 0.5), (1000, 0.8), (3000, 0.8)])
def test_store_sets_beta_from_the_frame_counter_it_is_given(frames, beta):
    # β from 0.2 to 0.8 over 1000 frames: 0.2 + 0.6 × min(1, frames / 1000); held at 0.8, not 1
    algo, env = build_algorithm(
        "maddpg", "replay.beta=0.2", "replay.beta_end=0.8", "collector.total_frames=1000"
    )
    rb = algo.make_buffer()
    assert _betas(rb) == [0.2, 0.2]
    batch = algo.make_collector(env).next()
    stats = algo.store(batch, rb, {"frames": frames, "behaviour_frames": 40})
    assert _betas(rb) == [pytest.approx(beta, abs=1e-12)] * 2
    assert stats["buffer/source0"] == 40 and stats["buffer/source1"] == 0
