"""PettingZoo's own conformance tests on every scenario in 2D and 3D."""

from functools import partial

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.test.state_test import state_test

from stt_env import nav2d_v0, nav3d_v0, scenarios

CASES = [(mod, name) for name in scenarios.names() for mod in (nav2d_v0, nav3d_v0)
         if (3 if mod is nav3d_v0 else 2) in scenarios.dims(name)]
IDS = [f"{mod.__name__.split('.')[-1]}-{name}" for mod, name in CASES]


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_parallel_api(mod, name):
    parallel_api_test(mod.parallel_env(scenario=name, max_cycles=300), num_cycles=300)


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_aec_api(mod, name):
    api_test(mod.env(scenario=name, max_cycles=200), num_cycles=200)


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_seed(mod, name):
    seed_test(partial(mod.env, scenario=name, max_cycles=100), num_cycles=100)
    parallel_seed_test(partial(mod.parallel_env, scenario=name, max_cycles=100), num_cycles=100)


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_max_cycles(mod, name):
    class Module:  # max_cycles_test takes a module with parallel_env/env
        parallel_env = staticmethod(partial(mod.parallel_env, scenario=name))
        env = staticmethod(partial(mod.env, scenario=name))

    max_cycles_test(Module)


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_render_headless(mod, name):
    render_test(partial(mod.env, scenario=name, max_cycles=50, render_size=(160, 160)))


@pytest.mark.parametrize("mod,name", CASES, ids=IDS)
def test_state(mod, name):
    state_test(mod.env(scenario=name, max_cycles=50), mod.parallel_env(scenario=name, max_cycles=50))
