"""Stable-Baselines3 and SuperSuit on the lifting task: our SB3 ``VecEnv`` (one policy for every
robot, ``PPO(..., seed=s)``), and PettingZoo's SuperSuit tutorial path."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the SB3 extra is not installed "
                    "(README, Install: the CPU build of torch, then pip install -e .[sb3])")

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor, VecNormalize  # noqa: E402

from ppssa_envs.lifting import lifting as lifting_v0  # noqa: E402
from ppssa_envs.lifting.lifting import AGENTS, INFO_KEYS  # noqa: E402
from ppssa_envs.lifting.sb3 import LiftingSB3VecEnv, sb3_vec_env  # noqa: E402

SB3_INFO_KEYS = set(INFO_KEYS) | {"TimeLimit.truncated"}


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the machine is shared; also makes the PPO runs deterministic
    yield
    torch.set_num_threads(threads)


def test_sb3_vec_env_equals_the_pettingzoo_env_with_same_step_autoreset():
    n, horizon = 4, 20
    venv = sb3_vec_env(n, horizon=horizon)
    assert isinstance(venv, VecEnv) and isinstance(venv, LiftingSB3VecEnv) and venv.num_envs == 12
    venv.seed(5)
    obs = venv.reset()
    singles = [lifting_v0.parallel_env(horizon=horizon) for _ in range(n)]
    for c, env in enumerate(singles):
        first, infos = env.reset(options={"episode_seed": venv.reset_infos[3 * c]["episode_seed"]})
        for i, agent in enumerate(AGENTS):
            np.testing.assert_array_equal(obs[3 * c + i], first[agent])
            assert venv.reset_infos[3 * c + i] == infos[agent]
    rng = np.random.default_rng(3)
    ends = {"failed": 0, "truncated": 0}
    for _ in range(60):
        actions = rng.uniform(0, 2.5, (n, 3))
        actions[:2, 0] = 100.0  # copies 0 and 1 slip, 2 and 3 reach the horizon
        actions = actions.astype(np.float32).reshape(-1, 1)
        obs, rewards, dones, infos = venv.step(actions)
        assert len(infos) == 12 and all(SB3_INFO_KEYS <= set(info) for info in infos)
        for c, env in enumerate(singles):
            single_obs, single_rewards, terms, truncs, single_infos = env.step(
                {agent: actions[3 * c + i] for i, agent in enumerate(AGENTS)})
            for i, agent in enumerate(AGENTS):
                row = 3 * c + i
                assert rewards[row] == single_rewards[agent]
                assert dones[row] == (terms[agent] or truncs[agent])
                assert infos[row]["TimeLimit.truncated"] == truncs[agent]
                assert {k: infos[row][k] for k in INFO_KEYS} == single_infos[agent]
                if dones[row]:
                    np.testing.assert_array_equal(infos[row]["terminal_observation"], single_obs[agent])
                else:
                    assert "terminal_observation" not in infos[row]
                    np.testing.assert_array_equal(obs[row], single_obs[agent])
            if dones[3 * c]:  # the returned observation is already the next episode's first
                ends["truncated" if truncs["robot_0"] else "failed"] += 1
                next_seed = venv.reset_infos[3 * c]["episode_seed"]
                first, _ = env.reset(options={"episode_seed": next_seed})
                np.testing.assert_array_equal(obs[3 * c:3 * c + 3], np.stack([first[a] for a in AGENTS]))
    assert ends["failed"] >= 4 and ends["truncated"] >= 4


def test_seed_gives_every_copy_its_own_reproducible_episodes():
    def first_seeds(seed):
        venv = sb3_vec_env(3)
        venv.seed(seed)
        venv.reset()
        return [info["episode_seed"] for info in venv.reset_infos]

    a = first_seeds(1)
    assert a == first_seeds(1) and a != first_seeds(2)
    assert len(set(a[::3])) == 3 and a[0] == a[1] == a[2]  # one episode per copy, shared by its robots
    unseeded = sb3_vec_env(3)
    assert unseeded.seed(7) == list(range(7, 16))  # SB3's per-row seeds, for compatibility
    venv = sb3_vec_env(2)
    venv.set_options({"episode_seeds": [11, 12]})
    venv.reset()
    assert [info["episode_seed"] for info in venv.reset_infos][::3] == [11, 12]


def test_sb3_vec_env_api_and_wrappers():
    venv = sb3_vec_env(2, horizon=15)
    assert venv.get_attr("params") == [venv.params] * 6 and venv.get_attr("render_mode", [0, 5]) == [None, None]
    assert venv.env_is_wrapped(VecMonitor) == [False] * 6
    assert venv.env_method("__repr__", indices=[1]) == ["LiftingSB3VecEnv(num_copies=2, num_envs=6)"]
    with pytest.raises(ValueError, match=r"indices \[6\]"):
        venv.get_attr("params", [6])
    wrapped = VecNormalize(VecMonitor(VecCheckNan(venv, raise_exception=True)))
    wrapped.seed(0)
    obs = wrapped.reset()
    assert obs.shape == (6, 5)
    episodes = 0
    for _ in range(40):
        obs, rewards, dones, infos = wrapped.step(np.full((6, 1), 3.0, dtype=np.float32))
        episodes += sum("episode" in info for info in infos)
        for info in infos:  # VecNormalize normalised the terminal observations it found
            assert "terminal_observation" not in info or info["terminal_observation"].shape == (5,)
    assert episodes >= 12  # two 15-step episodes per row
    with pytest.raises(ValueError, match=r"row 0 \(copy 0, robot_0\) is nan"):
        venv.step(np.full((6, 1), np.nan))
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()


def _train(seed, steps=3072):
    model = PPO("MlpPolicy", sb3_vec_env(8, horizon=50), n_steps=32, batch_size=256, n_epochs=2,
                seed=seed, device="cpu")
    model.learn(total_timesteps=steps)
    return model


def test_ppo_trains_on_the_vector_env_with_a_seed_and_is_reproducible():
    model = _train(seed=0)
    assert model.num_timesteps == 3072  # 8 copies x 3 robots x 32 steps x 4 rollouts
    again = _train(seed=0)
    for (name, a), (_, b) in zip(model.policy.state_dict().items(), again.policy.state_dict().items()):
        assert torch.equal(a, b), name
    other = _train(seed=1)
    assert any(not torch.equal(a, b) for a, b in zip(model.policy.state_dict().values(),
                                                        other.policy.state_dict().values()))
    mean, std = evaluate_policy(model, VecMonitor(sb3_vec_env(4, horizon=50)), n_eval_episodes=12)
    assert np.isfinite(mean) and np.isfinite(std)


def test_the_vector_envs_need_no_sb3_and_the_sb3_module_says_what_to_install():
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "import ppssa_envs.lifting.vector as lv, ppssa_envs.lifting.arbiter as la\n"
            "lv.LiftingVectorEnv(1).reset(seed=0); la.LiftingArbiterVectorEnv(1).reset(seed=0)\n"
            "try:\n    import ppssa_envs.lifting.sb3\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert 'pip install "ppssa[sb3]"' in out.stdout and "torch" in out.stdout


# --------------------------------------------------------------------------- SuperSuit, as in PettingZoo's SB3 tutorial
def _supersuit_vec_env(copies):
    import supersuit as ss

    env = ss.normalize_obs_v0(lifting_v0.parallel_env())  # needs the finite observation bounds
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")


def test_supersuit_path_trains_and_what_it_cannot_do():
    venv = _supersuit_vec_env(2)
    # SuperSuit 3.11's ConcatVecEnv has no seed(), which PPO(..., seed=s) calls
    with pytest.raises(AttributeError, match="seed"):
        PPO("MlpPolicy", venv, seed=0, device="cpu")
    # seeding it anyway: the inner Gymnasium vector env seeds copy i with s + i
    first = [info["episode_seed"] for info in venv.venv.reset(seed=3)[1]][::3]
    assert first == [info["episode_seed"] for info in venv.venv.reset(seed=3)[1]][::3] and len(set(first)) == 2
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=48, n_epochs=1, device="cpu")
    model.learn(total_timesteps=16 * 6)
    # on an episode's last step SuperSuit merges the next episode's reset info into the step's
    # info: the keys are ours, the values (failed, success, ...) are the new episode's
    venv.reset()
    for _ in range(40):
        _, _, dones, infos = venv.step(np.tile([[100.0], [0.0], [0.0]], (2, 1)).astype(np.float32))
        if dones.any():
            row = int(np.flatnonzero(dones)[0])
            assert "terminal_observation" in infos[row] and infos[row]["step"] == 0
            assert infos[row]["failed"] is False  # overwritten, though the object slipped
            break
    else:
        pytest.fail("no episode ended")
