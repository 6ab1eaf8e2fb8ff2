"""The back-wall guard (network.policy="guarded", agents/guard.py): the safe actions by hand, the
argmax over them, an invariant (no policy it guards ends an episode in the back wall, where the
same policy unguarded does), and the run that ships it."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig, make_train
from gdqn_jax.agents.guard import back_wall_safe, guarded_argmax, stopping_room
from gdqn_jax.env import StrikeEnv, make_params

PARAMS = make_params("paper")  # back wall of the mallet box at x = -20 + 2 = -18


def _obs(x, vx):
    return jnp.asarray([x, vx, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0], jnp.float32)


def test_the_safe_actions_by_hand():
    """x = -17.89, v_x = -1 (dt 0.05, a = 10): the step moves to x1 = -17.94. Then the x level
    -10 / -5 / 0 leaves v1 = -1.5 / -1.25 / -1, whose braking (3 / 3 / 2 steps at 0.5 per step
    less) runs 0.15 / 0.1125 / 0.075 further: past -18. Levels +5 and +10 leave -0.75 and -0.5,
    which stop within 0.05 and 0.025: short of it. Action k has x level k // 5."""
    safe = np.asarray(back_wall_safe(_obs(-17.89, -1.0), PARAMS))
    assert safe.tolist() == [k // 5 >= 3 for k in range(25)]
    room = np.asarray(stopping_room(_obs(-17.89, -1.0), PARAMS))[::5]  # one per x level
    np.testing.assert_allclose(room, [-0.09, -0.0525, -0.015, 0.01, 0.035], atol=1e-5)
    # far from the wall every action is safe; moving away from it too
    assert np.asarray(back_wall_safe(_obs(-10.0, -1.0), PARAMS)).all()
    assert np.asarray(back_wall_safe(_obs(-17.89, 2.0), PARAMS)).all()


def test_the_argmax_over_the_safe_actions_and_the_plain_one_where_none_is():
    q = jnp.arange(25.0)[::-1]  # action 0 is the best, then 1, ...
    assert int(guarded_argmax(q, _obs(-17.89, -1.0), PARAMS)) == 15  # the best safe one
    assert int(guarded_argmax(q, _obs(-10.0, 0.0), PARAMS)) == 0
    # at -17.99 going back at 5 the step itself reaches the wall: no action is safe, and the
    # guard brakes hardest (x level +10: actions 20-24), the best of those by q
    doomed = _obs(-17.99, -5.0)
    assert not np.asarray(back_wall_safe(doomed, PARAMS)).any()
    assert int(guarded_argmax(q, doomed, PARAMS)) == 20


def _back_wall_ends(guarded: bool, episodes: int = 64) -> int:
    """Episodes of a random policy leaning back (each step's Q-values drawn afresh, plus a
    preference for the backward x levels), from spawn-box layouts, that end with the mallet
    against the back wall."""
    env, lo = StrikeEnv(), PARAMS.mallet_box[0][0]
    lean = -jnp.repeat(jnp.linspace(-1.0, 1.0, 5), 5)  # action k's x level is k // 5

    def episode(key):
        reset_key, key = jax.random.split(key)
        state = env.reset(reset_key, PARAMS)[1]

        def body(carry, k):
            s, done, hit = carry
            obs = env.observation(s)
            q = jax.random.normal(k, (25,)) + lean
            a = guarded_argmax(q, obs, PARAMS) if guarded else jnp.argmax(q)
            _, s2, _, term, trunc, info = env.step(None, s, a, PARAMS)
            back = info["wall"] & (s2.mallet_pos[0] <= lo)
            return (s2, done | term | trunc, hit | (~done & back)), None

        steps = jax.random.split(key, int(PARAMS.max_steps_in_episode))
        (_, _, hit), _ = jax.lax.scan(body, (state, jnp.bool_(False), jnp.bool_(False)), steps)
        return hit

    keys = jax.random.split(jax.random.key(1), episodes)
    return int(jnp.sum(jax.jit(jax.vmap(episode))(keys)))


def test_no_guarded_episode_ends_in_the_back_wall():
    assert _back_wall_ends(guarded=False) > 0  # the positive control: the unguarded policy does
    assert _back_wall_ends(guarded=True) == 0


def test_a_guarded_run_scores_and_ships_the_guarded_argmax():
    config = TrainConfig.from_settings(total_steps=200, chunk_steps=100, buffer_size=500,
                                       batch_size=16, hidden=(16, 16), learning_starts=32,
                                       policy="guarded").validate()
    env = StrikeEnv()
    trainer = make_train(config, env, PARAMS)
    from gdqn_jax.agents.gdqn import make_hparams
    params = trainer.init(jax.random.key(0), make_hparams("gdqn")).params
    obs = jnp.stack([_obs(-17.89, -1.0), _obs(-10.0, 0.0)])
    got = np.asarray(trainer.policy(params, obs))
    q = trainer.q_values(params, obs)
    want = [int(guarded_argmax(q[i], obs[i], PARAMS)) for i in range(2)]
    assert got.tolist() == want and got[0] >= 15


def test_the_setting_is_refused_where_it_cannot_apply():
    with pytest.raises(ValueError, match=r"network\.policy = 'guarded': DDPG"):
        TrainConfig.from_settings(algo="ddpg", policy="guarded").validate()
    TrainConfig.from_settings(goals="uniform", features="learned_aim", teacher="aimed",
                              policy="guarded").validate()  # a goal run takes it


@pytest.mark.integration
def test_load_policy_flies_the_guard_of_a_guarded_run_and_any_run_may_be_guarded(tmp_path):
    from gdqn_jax.cli import main
    from gdqn_jax.policy import guarded_policy, load_policy

    tiny = ["--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
            "--set", "hidden=8", "--set", "learning_starts=32", "--set", "num_eval_layouts=2",
            "--no-progress", "--no-gif", "--no-plot", "--total-steps", "50"]
    for name, extra in (("plain", []), ("guarded", ["--set", "policy=guarded"])):
        assert main(["train", "--out", str(tmp_path / name), *tiny, *extra]) == 0
    plain, shipped = load_policy(tmp_path / "plain"), load_policy(tmp_path / "guarded")
    obs = jnp.stack([_obs(-17.89, -1.0), _obs(-10.0, 0.0)])
    for pol in (shipped, guarded_policy(plain)):
        q = pol.q(obs)
        want = [int(guarded_argmax(q[i], obs[i], PARAMS)) for i in range(2)]
        assert np.asarray(pol.act(obs)).tolist() == want
        assert int(pol.act(obs[0])) >= 15  # a single observation too
    assert np.asarray(plain.act(obs)).tolist() == np.argmax(np.asarray(plain.q(obs)), -1).tolist()
    with pytest.raises(ValueError, match="continuous"):
        guarded_policy(load_policy(Path(__file__).parents[1] / "data" / "tiny_ddpg"))
