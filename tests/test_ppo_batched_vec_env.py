"""policies.ppo.batched_vec_env.BatchedVecEnv gives SB3 what ParallelEnvVec gives it,
row for row (observations, rewards, dones, terminal observations, time-limit
flags), with all env copies in one compiled call."""
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from policies.ppo import ParallelEnvVec  # noqa: E402
from policies.ppo.batched_vec_env import BatchedVecEnv  # noqa: E402
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402


@pytest.mark.parametrize("mod,kw,repeat,frame", [
    (nav2d_v0, dict(scenario="random_swap", n_agents=4, max_cycles=23), 5, "target"),
    (nav3d_v0, dict(scenario="random_swap", n_agents=3, max_cycles=17), 1, "world"),
    (nav2d_v0, dict(scenario="swap_circle", n_agents=5, terminate_on_collision=True), 3, "world")])
def test_batched_vec_env_is_the_sequential_one(mod, kw, repeat, frame):
    E = 3
    seq = ParallelEnvVec(lambda: mod.parallel_env(**kw), n_envs=E, seed=5, action_repeat=repeat, frame=frame)
    bat = BatchedVecEnv(mod.vector_env(E, **kw), seed=5, action_repeat=repeat, frame=frame)
    a, b = seq.reset(), bat.reset()
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(60):
        act = rng.uniform(-1, 1, (seq.num_envs,) + seq.action_space.shape).astype(np.float32)
        if kw.get("terminate_on_collision"):   # head for the centre so that agents meet
            base = seq.envs[0].unwrapped
            act[:] = np.clip(-np.tile(base.pos, (E, 1)) / 4.0, -1, 1)
        seq.step_async(act)
        bat.step_async(act)
        (oa, ra, da, ia), (ob, rb, db, ib) = seq.step_wait(), bat.step_wait()
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        for x, y in zip(ia, ib):
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
                assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
        dones += int(da.sum())
    assert dones > 0
