"""The batched env (nav2d_v0.vector_env, nav3d_v0.vector_env): every copy is the
single env with its seed, bit for bit, auto-reset keeps the final observation."""
import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0


@pytest.mark.parametrize("mod,kw", [(nav2d_v0, dict(scenario="random_swap", n_agents=5)),
                                    (nav3d_v0, dict(scenario="random_swap", n_agents=4)),
                                    (nav2d_v0, dict(scenario="narrow_passage")),
                                    (nav2d_v0, dict(scenario="swap_circle", n_agents=6, max_cycles=40))])
def test_each_copy_is_the_single_env_with_its_seed(mod, kw):
    """Copy e under the same actions as a single env reset with seed + e: the
    same observations, rewards, costs and positions at every step, across an
    auto-reset (the final observation kept, the next episode continuing the
    copy's own random stream as the single env's reset(seed=None) does)."""
    E = 3
    vec = mod.vector_env(E, **kw)
    singles = [mod.parallel_env(**kw) for _ in range(E)]
    obs, _ = vec.reset(seed=7)
    ref = [s.reset(seed=7 + e)[0] for e, s in enumerate(singles)]
    for e in range(E):
        np.testing.assert_array_equal(obs[e], np.stack([ref[e][a] for a in singles[e].possible_agents]))
    rng = np.random.default_rng(0)
    d, n = vec.dim, vec.n_agents
    resets = 0
    for step in range(120):
        pos = vec.pos
        act = -0.8 * pos + rng.normal(size=(E, n, d))   # to the centre: contacts happen
        obs, rew, term, trunc, infos = vec.step(act)
        for e, env in enumerate(singles):
            o, r, te, tr, inf = env.step(act[e])
            agents = env.possible_agents
            assert rew[e].tolist() == [r[a] for a in agents]
            assert trunc[e].tolist() == [tr[a] for a in agents]
            np.testing.assert_array_equal(infos["cost"][e], env.unwrapped.step_arrays["cost"])
            last = np.stack([o[a] for a in agents])
            if infos["_final_observation"][e]:
                resets += 1
                np.testing.assert_array_equal(infos["final_observation"][e], last)
                o, _ = env.reset()
                last = np.stack([o[a] for a in agents])
            np.testing.assert_array_equal(obs[e], last)
            np.testing.assert_array_equal(vec.pos[e], env.unwrapped.pos)
    if kw.get("max_cycles"):
        assert resets == E * (120 // kw["max_cycles"])


def test_vector_env_refuses_what_it_does_not_run():
    with pytest.raises(ValueError, match="nominal dynamics"):
        nav2d_v0.vector_env(2, scenario="random_swap", dynamics="randomized")
    with pytest.raises(ValueError, match="static obstacles"):
        nav2d_v0.vector_env(2, scenario="arena")
    vec = nav3d_v0.vector_env(2, scenario="random_swap", n_agents=3)
    vec.reset(seed=0)
    pos = vec.pos.copy()
    bad = np.zeros((2, 3, 3))
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="env 1, agent_2 is not finite"):
        vec.step(bad)
    with pytest.raises(ValueError, match=r"shape \(num_envs, n_agents, dim\)"):
        vec.step(bad[0])
    np.testing.assert_array_equal(vec.pos, pos)
    assert vec.steps.tolist() == [0, 0]
