from torchrl.envs.utils import check_env_specs

from paint_rl.env import make_env


def test_env_specs_smoke(bank):
    env = make_env(4, references=bank, seed=0)
    check_env_specs(env)
    td = env.rollout(5)
    assert td["observation"].shape == (4, 5, 12, 41, 41)
