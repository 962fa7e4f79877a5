"""Every docstring example in ``sdamarl/`` and ``envs/`` runs and prints what it shows: the
examples are documentation a user copies, so they are tested like the code (``doctest``)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import envs
import sdamarl


def _modules_with_examples() -> list[str]:
    names = []
    for package in (envs, sdamarl):
        found = [package.__name__]
        found += [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")]
        for name in found:
            tests = doctest.DocTestFinder().find(importlib.import_module(name))
            if any(t.examples for t in tests):
                names.append(name)
    return sorted(names)


MODULES = _modules_with_examples()


def test_the_examples_are_found():
    assert {"sdamarl.benchmark.stats", "sdamarl.benchmark.ledger"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run_as_shown(name):
    result = doctest.testmod(importlib.import_module(name), verbose=False, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in {name} differ (above)"
