"""recipes/bench_update.py's bare-tensor references compute the Learner's update: the same losses,
priorities, gradients and updated weights on batches sampled from a run's buffer (its timings are
measured on an idle machine, never asserted here)."""

from __future__ import annotations

import pytest
from recipe_runs import TINY, load_recipe

from sdamarl.loop import Run, configure


@pytest.fixture(scope="module")
def bench():
    return load_recipe("bench_update")


def _filled_run(bench, name: str, *extra: str) -> Run:
    """A TINY run of ``name`` whose buffer is filled and whose Learner has run its first round."""
    run = Run(configure(name, [*TINY, *extra]), evaluation=False)
    bench.fill(run)
    return run


def _check(bench, name: str, *extra: str, **kwargs) -> None:
    run = _filled_run(bench, name, *extra)
    try:
        bench.check_equal(run, **kwargs)
    finally:
        run.collector.shutdown()


@pytest.mark.parametrize("name", ["maddpg", "matd3", "iddpg", "masac", "maac"])
def test_reference_matches_the_learner_on_a_tiny_run(bench, name):
    _check(bench, name, updates=2)  # MATD3: one update with the delayed actor, one without


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        (
            "maddpg",
            [
                "network.share_critic=false",
                "network.share_actor=true",
                "algo.grad_clip=0.5",
                "algo.loss_function=smooth_l1",
                "algo.actor_lr=3e-4",
            ],
        ),
        ("matd3", ["env.scenario=4v2", "algo.grad_clip=0.5", "algo.policy_delay=3", "algo.critic_lr=3e-4"]),
        ("masac", ["network.share_critic=false", "algo.grad_clip=0.5", "algo.loss_function=l1"]),
        (
            "maac",
            [
                "network.share_critic=false",
                "algo.attention_query=state_action",
                "algo.encoder_depth=2",
                "algo.attention_heads=2",
            ],
        ),
    ],
)
def test_reference_matches_the_learner_off_the_defaults(bench, name, extra):
    _check(bench, name, *extra, updates=3)


@pytest.mark.parametrize("name", ["matd3", "masac"])
def test_reference_matches_the_learner_on_the_module_path_too(bench, name):
    """The runs above learn on update_path=fast (the default); the reference also matches a Learner
    over the loss module's own forward (``path_learner(run, fast=False)``)."""
    run = _filled_run(bench, name)
    try:
        learner = bench.path_learner(run, fast=False)
        assert learner.steps[0].forward is None
        bench.check_equal(run, updates=2, learner=learner)
    finally:
        run.collector.shutdown()


def test_check_fails_when_the_reference_sees_another_batch(bench):
    with pytest.raises(AssertionError, match="loss_value"):
        _check(bench, "maddpg", updates=1, perturb=lambda b: b._replace(reward=b.reward + 1e-3))


@pytest.mark.parametrize("name", ["matd3", "masac"])
def test_check_fails_when_the_reference_draws_other_noise(bench, name):
    with pytest.raises(AssertionError, match="loss_qvalue"):  # smoothing noise / next action
        _check(bench, name, updates=1, reference_seed=1000)


def _rows(out: str) -> list[list[str]]:
    return [[c.strip() for c in line.split("|")] for line in out.splitlines() if line.count("|") > 2]


def test_bench_update_prints_a_row_per_algorithm_and_thread_count(bench, capsys):
    bench.main(
        ["--algorithms", "maddpg", "matd3", "--threads", "1", "--repeats", "1", "--warmup", "1", *TINY]
    )
    rows = _rows(capsys.readouterr().out)
    assert rows[0][:5] == ["algorithm", "threads", "Learner (ms)", "fixed batch (ms)", "reference (ms)"]
    assert rows[0][7:11] == ["fast (ms)", "fast fixed (ms)", "ratio fast", "ratio fast fixed"]
    assert [r[:2] for r in rows[1:]] == [["maddpg", "1"], ["matd3", "1"]]
    for row in rows[1:]:
        assert all(float(c) > 0 for c in row[2:11]) and row[-1] == "equal"
