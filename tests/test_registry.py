"""The algorithm layer's structure: algorithms register themselves, own their allowed values and
find their yaml by name; every way of building one from a config refuses the same bad values."""

from __future__ import annotations

import importlib.util
import re
import sys
import textwrap

import pytest
from omegaconf import OmegaConf
from recipe_runs import ROOT, TINY, load_recipe

from sdamarl.algorithms import ALGORITHMS, MADDPG, Algorithm, get_algorithm, register_algorithm
from sdamarl.algorithms.base import COMMON_CHOICES
from sdamarl.algorithms.registry import LOSS_REGISTRIES, register_loss, resolve_loss
from sdamarl.loop import configure, recipe
from sdamarl.runs import load_run

BUILT_IN = ("sdamarl", "maddpg", "matd3", "masac", "maac", "mappo", "ma_a3c", "dsbm", "iddpg")


def _choice_keys() -> list[tuple[str, str]]:
    return [(name, key) for name in BUILT_IN for key in {**COMMON_CHOICES, **ALGORITHMS[name].choices}]


def test_there_is_no_trainer_module():
    assert importlib.util.find_spec("sdamarl.trainer") is None


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_algorithm_is_registered_under_its_recipe_and_yaml_name(name):
    cls = get_algorithm(name)
    assert cls.name == name and cls.label
    assert cls.config_path() == ROOT / "recipes" / f"{name}.yaml" and cls.config_path().exists()
    assert (ROOT / "recipes" / f"{name}.py").exists()
    assert configure(name, TINY).algorithm == name  # the saved config names it (evaluate rebuilds it)


def test_every_built_in_algorithm_is_exported_by_the_package():
    import sdamarl.algorithms as package

    built_in = {c for c in ALGORITHMS.values() if c.__module__.startswith("sdamarl.algorithms.")}
    assert {c.name for c in built_in} == set(BUILT_IN)
    for cls in built_in:
        assert cls.__name__ in package.__all__ and getattr(package, cls.__name__) is cls, cls.__name__


def test_a_decorated_class_registers_itself_and_an_unknown_name_is_refused():
    @register_algorithm
    class Dummy(Algorithm):
        name = "dummy_for_test"

    try:
        assert get_algorithm("dummy_for_test") is Dummy
    finally:
        del ALGORITHMS["dummy_for_test"]
    with pytest.raises(ValueError, match=r"unknown algorithm 'nope'; allowed: "):
        recipe("nope")
    with pytest.raises(ValueError, match="has no name"):
        register_algorithm(type("Nameless", (Algorithm,), {}))


def test_a_taken_name_is_refused_naming_both_classes_and_the_first_is_kept():
    class First(Algorithm):
        name = "taken_for_test"

    class Second(Algorithm):
        name = "taken_for_test"

    register_algorithm(First)
    try:
        here = f"{__name__}.test_a_taken_name_is_refused_naming_both_classes_and_the_first_is_kept.<locals>"
        message = (
            f"algorithm name 'taken_for_test' is already registered to {here}.First; refusing {here}.Second"
        )
        with pytest.raises(ValueError, match=re.escape(message)):
            register_algorithm(Second)
        assert get_algorithm("taken_for_test") is First
        assert register_algorithm(First) is First  # the same class again: accepted, nothing changes
        assert get_algorithm("taken_for_test") is First
    finally:
        ALGORITHMS.pop("taken_for_test", None)
    # a subclass that inherits a built-in's name and is decorated: refused, the built-in kept
    builtin = re.escape("'maddpg' is already registered to sdamarl.algorithms.maddpg.MADDPG; refusing ")
    with pytest.raises(ValueError, match=builtin):

        @register_algorithm
        class Copy(MADDPG):
            pass

    assert get_algorithm("maddpg") is MADDPG


def test_a_taken_loss_name_is_refused_and_the_first_factory_kept():
    def first(algorithm, algo): ...

    def second(algorithm, algo): ...

    register_loss("step", "taken_for_test", first)
    try:
        taken = r"step loss 'taken_for_test' is already registered to \S+\.first; refusing \S+\.second "
        with pytest.raises(ValueError, match=taken):
            register_loss("step", "taken_for_test")(second)
        assert LOSS_REGISTRIES["step"]["taken_for_test"] is first
        register_loss("critic", "taken_for_test", second)  # another kind: another registry
        assert LOSS_REGISTRIES["critic"]["taken_for_test"] is second
    finally:
        LOSS_REGISTRIES["step"].pop("taken_for_test", None)
        LOSS_REGISTRIES["critic"].pop("taken_for_test", None)
    with pytest.raises(ValueError, match=r"actor loss 'bc_regularised' is already registered to sdamarl\."):
        register_loss("actor", "bc_regularised", second)


_RELOADED = """
from sdamarl.algorithms import Algorithm, register_algorithm, register_loss


@register_algorithm
class Reloaded(Algorithm):
    name = "reloaded_for_test"


@register_loss("step", "reloaded_for_test")
def factory(algorithm, algo): ...
"""


def test_the_same_class_reloaded_replaces_itself_and_a_copy_elsewhere_is_refused(tmp_path, monkeypatch):
    """The rule: the same ``__module__`` and ``__qualname__`` is the same definition run again (a
    module re-imported); the newer object replaces the older. The same file under another module
    name is another class."""
    (tmp_path / "registry_reload_for_test.py").write_text(textwrap.dedent(_RELOADED))
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        mod = importlib.import_module("registry_reload_for_test")
        first = mod.Reloaded
        mod = importlib.reload(mod)
        assert mod.Reloaded is not first and mod.Reloaded.__qualname__ == first.__qualname__
        assert get_algorithm("reloaded_for_test") is mod.Reloaded
        assert LOSS_REGISTRIES["step"]["reloaded_for_test"] is mod.factory
        path = tmp_path / "registry_reload_for_test.py"
        spec = importlib.util.spec_from_file_location("another_name", path)  # a copy elsewhere
        with pytest.raises(ValueError, match=re.escape("refusing another_name.Reloaded")):
            spec.loader.exec_module(importlib.util.module_from_spec(spec))
        assert get_algorithm("reloaded_for_test") is mod.Reloaded
    finally:
        ALGORITHMS.pop("reloaded_for_test", None)
        LOSS_REGISTRIES["step"].pop("reloaded_for_test", None)
        sys.modules.pop("registry_reload_for_test", None)


def test_a_recipe_runs_only_its_own_algorithm():
    with pytest.raises(ValueError, match="bad value for 'algorithm': 'matd3'"):
        configure("maddpg", [*TINY, "algorithm=matd3"])


@pytest.mark.parametrize(("name", "key"), _choice_keys())
def test_a_bad_choice_is_refused_by_the_recipe_and_by_the_class(name, key):
    with pytest.raises(ValueError, match=re.escape(f"bad value for '{key}'")):
        configure(name, [*TINY, f"{key}=not_a_choice"])
    cfg = configure(name, TINY)  # a config that skipped the recipe (load_run, bench_train, user code)
    OmegaConf.update(cfg, key, "not_a_choice")
    with pytest.raises(ValueError, match=re.escape(f"bad value for '{key}': 'not_a_choice'; allowed: ")):
        get_algorithm(name)(cfg, None)  # refused before anything is built


@pytest.mark.parametrize(("name", "key"), [k for k in _choice_keys() if k[1] != "algo.loss_function"][:4])
def test_load_run_refuses_a_saved_config_with_a_bad_choice(tmp_path, name, key):
    cfg = configure(name, [*TINY, f"out_dir={tmp_path}"])
    OmegaConf.update(cfg, key, "not_a_choice")
    OmegaConf.save(cfg, tmp_path / "config.yaml")
    (tmp_path / "checkpoint.pt").write_bytes(b"")  # never read: the config is refused first
    with pytest.raises(ValueError, match=re.escape(f"bad value for '{key}'")):
        load_run(tmp_path)


def test_bench_train_refuses_a_bad_choice():
    mod = load_recipe("bench_train")
    with pytest.raises(ValueError, match=re.escape("bad value for 'algo.schedule'")):
        mod.Round("sdamarl", [*TINY, "algo.schedule=quadratic"])
    with pytest.raises(ValueError, match=re.escape("bad value for 'algo.loss_function'")):
        mod.Round("matd3", [*TINY, "algo.loss_function=l3"])


def test_a_recipe_is_its_algorithm_box_and_one_line_of_wiring():
    """No recipe repeats the loop or the checks: below its docstring (the algorithm box) a recipe is
    the script boilerplate and ``recipe(name)``."""
    for path in sorted((ROOT / "recipes").glob("*.py")):
        if path.stem not in ALGORITHMS:
            continue
        code = [line for line in path.read_text().split('"""', 2)[2].splitlines() if line.strip()]
        assert f'configure, main = recipe("{path.stem}")' in " ".join(code), path.name
        assert len(code) <= 8, path.name


def test_every_import_the_readme_and_the_docs_show_works():
    """``from sdamarl... import ...`` / ``from envs import ...`` lines of README.md and docs/*.md."""
    lines = set()
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for line in path.read_text().splitlines():
            line = line.strip()
            if re.match(r"^from (sdamarl|envs)(\.\w+)* import [\w, ]+$", line):
                lines.add(line)
    assert any("register_loss" in line for line in lines)
    for line in sorted(lines):
        exec(line, {})  # raises ImportError naming the module or the name


def test_the_docs_show_iddpg_s_class_as_the_module_has_it():
    """docs/algorithms.md's "Adding an algorithm" quotes the whole IDDPG class, verbatim."""
    doc = (ROOT / "docs" / "algorithms.md").read_text()
    block = re.search(r"```python\n(   @register_algorithm\n   class IDDPG\(MADDPG\):.*?)   ```", doc, re.S)
    assert block, "no IDDPG example in docs/algorithms.md"
    quoted = textwrap.dedent(block.group(1))
    source = (ROOT / "sdamarl" / "algorithms" / "iddpg.py").read_text()
    assert source.endswith(quoted), quoted


def test_the_custom_loss_example_registers_a_loss_the_recipe_builds():
    spec = importlib.util.spec_from_file_location(
        "custom_loss_example", ROOT / "recipes" / "custom_loss_example.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)  # registers "bc_min_q"
    again = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(again)  # loaded again under the same module name: the same factory, accepted
    assert resolve_loss("actor", "bc_min_q") is again.bc_min_q
    cfg = configure("sdamarl", [*TINY, "algo.actor_loss=bc_min_q", "algo.base=matd3", "algo.bc_weight=0.2"])
    from sdamarl.collect import make_env

    algo = get_algorithm("sdamarl")(cfg, make_env(cfg.env, 2, seed=0))
    assert algo.actor_loss.q_head == "min" and algo.actor_loss.bc_coef == 0.0
    algo.diffusion_updates = cfg.algo.ema_start
    algo._switch_bc()
    assert algo.actor_loss.bc_coef == 0.2


@pytest.mark.parametrize("name", BUILT_IN)
def test_lr_scale_multiplies_every_optimiser_s_rate(name):
    """``algo.lr_scale`` (the tuning sweep's knob) scales each of an algorithm's rates, whatever
    its own keys (actor_lr, critic_lr, alpha_lr, diffusion_lr): 0.5 and 3 against 1, per optimiser."""
    from recipe_runs import build_algorithm

    def rates(scale: float) -> dict[str, float]:
        algo, _ = build_algorithm(name, f"algo.lr_scale={scale}", "algo.critic_lr=2.0e-3")
        learner = algo.make_learner(None)
        return {n: o.param_groups[0]["lr"] for n, o in learner.optimisers.items()}

    base, half, triple = rates(1.0), rates(0.5), rates(3.0)
    assert base and set(base) == set(half) == set(triple)
    for n, lr in base.items():
        assert half[n] == pytest.approx(0.5 * lr) and triple[n] == pytest.approx(3.0 * lr), n
    assert len(set(base.values())) > 1  # critic_lr differs from lr: each rate is scaled, not replaced
    with pytest.raises(ValueError, match=r"lr_scale must be a positive factor, got 0\.0"):
        rates(0.0)
