"""The goal-conditioned task (env/goals.py) and its Gymnasium face (wrappers/gym_goal.py)."""

from __future__ import annotations

import math

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax.env import goals
from gdqn_jax.env.goals import GoalStrikeEnv, goal_distribution, parse_goals, with_goal
from gdqn_jax.env.params import make_params
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.teachers import goal_teacher_action
from gdqn_jax.wrappers.gym_goal import AirHockeyGoalGym

P = make_params("paper")
ENV = GoalStrikeEnv()


def _info(v, pos, strike=True, crosses=True):
    return {"strike": strike, "crosses": crosses, "puck_vel_after": np.float32(v),
            "strike_pos": np.float32(pos)}


# r_c = 50, c = 100, w = 1, d = 2, r_time = 0.5; the goal line at x = 20, the walls' bounce
# line at |y| = 9 (y_max - puck radius)
@pytest.mark.parametrize("achieved, desired, v, expected", [
    # straight at the target from (-5, 0): V = 20, r_d = c
    ([0.0, 0.0], [0.0, 0.0], [20.0, 0.0], 50 + 400 + 100 - 0.5),
    # a crossing 1.5 from the target (y_g = -1): r_d = c exp(-d (1.5 - w)); V along (25, -1)
    ([0.5, 0.0], [-1.0, 0.0], [20.0, 0.0],
     50 + (20 * 25 / math.sqrt(626)) ** 2 + 100 * math.exp(-1.0) - 0.5),
    # a bank off +y aimed at y_g = 0.5: the target's mirror is (20, 17.5), the unfolded path from
    # (-5, 0) runs along (25, 17.5), the puck's velocity with it: V = |v|, r_d = c
    ([0.5, 1.0], [0.5, 1.0], [15.0, 10.5], 50 + 15.0**2 + 10.5**2 + 100 - 0.5),
    # the same strike had it touched the -y wall first: no accuracy credit
    ([0.5, -1.0], [0.5, 1.0], [15.0, 10.5], 50 + 15.0**2 + 10.5**2 - 0.5),
    # a direct target's accuracy is paid only with no side wall before the line (the skill's
    # reward, the default)
    ([0.0, 1.0], [0.0, 0.0], [20.0, 0.0], 50 + 400 - 0.5),
    ([0.0, -1.0], [0.0, 0.0], [20.0, 0.0], 50 + 400 - 0.5),
])
def test_compute_reward_by_hand(achieved, desired, v, expected):
    env = AirHockeyGoalGym()
    r = env.compute_reward(np.float32(achieved), np.float32(desired), _info(v, [-5.0, 0.0]))
    assert r.shape == () and float(r) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("reward, banked_direct", [("skill", 50 + 400 - 0.5),
                                                   ("any", 50 + 400 + 100 - 0.5)])
def test_the_paper_any_path_reward_is_one_setting_away(reward, banked_direct):
    # a direct goal's banked crossing at the target pays r_d only under "any"; a bank goal's
    # reward is the same under both (its own wall first, else nothing)
    env = AirHockeyGoalGym(goal_reward=reward)
    info = _info([20.0, 0.0], [-5.0, 0.0])
    r = env.compute_reward(np.float32([[0.0, 1.0], [0.5, -1.0], [0.5, 1.0]]),
                           np.float32([[0.0, 0.0], [0.5, 1.0], [0.5, 1.0]]), info)
    v = 20.0 * 25 / math.sqrt(25**2 + 17.5**2)  # V along the bank's unfolded path (25, 17.5)
    np.testing.assert_allclose(r, [banked_direct, 50 + v * v - 0.5, 50 + v * v + 100 - 0.5],
                               rtol=1e-5)


def _replay_in_goal_env(gp, xy, goal, actions):
    """The goal env's rewards and infos along a plan from layout xy towards goal."""
    _, state = ENV.reset_at(gp, jnp.float32(xy), jnp.float32(goal))
    out = []
    for a in actions:
        _, state, r, te, tr, info = ENV.step(None, state, a, gp)
        out.append((float(r), jax.device_get(info)))
        if te or tr:
            break
    return out


def _strike_step(steps):
    return next((r, info) for r, info in steps if info["strike"])


def test_a_banked_puck_in_a_direct_episode_and_a_straight_one_in_a_bank_episode_earn_no_accuracy():
    # plans of the shipped any-path oracle (one direct pair it banks, one it shoots straight),
    # flown in the goal env: each strike's reward is r_c + sign(V) V^2 - r_time with no r_d
    # under the skill's reward, though the crossing lies within the reward's window of y_g
    from gdqn_jax.env import rewards
    from gdqn_jax.oracle.results import shipped_oracle

    data = shipped_oracle("paper", "goals_any_eval")
    direct = [e for e in data["layouts"] if e["skill"] == "direct" and e["goal"]]
    near = [e for e in direct if abs(e["cross_y"] - e["target"][0]) <= float(P.accuracy_window)]
    banked = next(e for e in near if e["first_wall"] != 0)
    straight = next(e for e in near if e["first_wall"] == 0)
    skill_p = ENV.default_params
    any_p = goals.goal_params(P, skill_p.goals, "any")
    cases = [(banked, banked["target"], True), (straight, [straight["target"][0], 1.0], False),
             (straight, [straight["target"][0], -1.0], False)]
    for e, goal, paid_under_any in cases:
        r, info = _strike_step(_replay_in_goal_env(skill_p, e["puck_xy"], goal, e["actions"]))
        target = with_goal(P, jnp.float32(goal), goals.ANY_PATH)
        speed = float(rewards.speed_term(jnp.asarray(info["puck_vel_after"]),
                                         jnp.asarray(info["strike_pos"]), target))
        no_accuracy = float(P.strike_bonus) + speed - float(P.time_penalty)
        assert r == pytest.approx(no_accuracy, rel=1e-5, abs=1e-4), e["name"]
        assert not info["is_success"]
        r_any, _ = _strike_step(_replay_in_goal_env(any_p, e["puck_xy"], goal, e["actions"]))
        r_d = float(P.accuracy_scale)  # within the window: the whole term
        assert r_any == pytest.approx(no_accuracy + (r_d if paid_under_any else 0.0),
                                      rel=1e-5, abs=1e-4), e["name"]


def test_no_strike_pays_the_time_penalty_whatever_the_goal():
    env = AirHockeyGoalGym()
    r = env.compute_reward(np.zeros((3, 2), np.float32), np.float32([[0, 0], [1, 1], [-1, -1]]),
                           _info([0, 0], [-5, 0], strike=False, crosses=False))
    np.testing.assert_array_equal(r, np.float32([-0.5] * 3))


@pytest.mark.parametrize("reward, bank", [("any", 0), ("skill", 2)])
def test_the_fixed_centre_goal_is_todays_env_bit_for_bit(reward, bank):
    # the goal env at its fixed goal (direct at 0) against the striking env, one program each,
    # the same actions from the same keys: the same states, rewards and ends. Under the paper's
    # any-path reward that is today's env; under the skill's, the striking env whose direct
    # shot is paid only without a side wall first (EnvParams.bank = rewards.STRAIGHT)
    strike = StrikeEnv()
    gp = goals.goal_params(P, ENV.default_params.goals, reward)
    P_ = P.replace(bank=jnp.float32(bank))
    acts = jax.random.randint(jax.random.key(3), (60,), 0, 25)

    def both(key):
        _, s = strike.reset(key, P)
        _, g = ENV.reset(key, gp)

        def body(c, a):
            s, g = c
            _, s2, r, te, tr, _ = strike.step(None, s, a, P_)
            _, g2, rg, teg, trg, _ = ENV.step(None, g, a, gp)
            return (s2, g2), (r, rg, te, teg, s2.mallet_pos, g2.env.mallet_pos)

        return jax.lax.scan(body, (s, g), acts)[1]

    r, rg, te, teg, m, mg = jax.device_get(jax.jit(jax.vmap(both))(
        jax.random.split(jax.random.key(0), 8)))
    np.testing.assert_array_equal(r, rg)
    np.testing.assert_array_equal(te, teg)
    np.testing.assert_array_equal(m, mg)


def test_the_goal_survives_reset_step_and_autoreset_and_the_observation_carries_it():
    gp = ENV.default_params.replace(goals=goal_distribution(P, "uniform"))
    view = gdqn_jax.as_gymnax(ENV)

    def run(key):
        obs, state = view.reset(key, gp)

        def body(c, k):
            obs, state = c
            a = goal_teacher_action(state, gp, 100.0)
            obs2, state2, r, done, info = view.step(k, state, a, gp)
            return (obs2, state2), (obs[8:], state.goal, info["final_obs"][8:], obs2[8:],
                                    state2.goal, done)

        return jax.lax.scan(body, (obs, state), jax.random.split(key, 120))[1]

    before, goal, final, after, goal2, done = jax.device_get(jax.jit(run)(jax.random.key(5)))
    assert done.sum() >= 2  # two episodes ended: two new goals drawn
    np.testing.assert_array_equal(before, goal)  # the observation carries the state's goal
    np.testing.assert_array_equal(final, goal)  # the step's own next obs keeps it
    np.testing.assert_array_equal(after, goal2)
    np.testing.assert_array_equal(goal2[~done], goal[~done])  # unchanged within an episode
    assert np.all(goal2[done] != goal[done])  # a new one after each end
    assert set(np.unique(goal[:, 1])) <= {-1.0, 0.0, 1.0}
    assert np.all(np.abs(goal[:, 0]) <= goals.scoring_band(P))


def test_the_step_reward_is_compute_reward_for_every_transition_of_a_rollout():
    # the Gymnasium face's reward is compute_reward's and equals the pure env's step reward; a
    # strike priced under other goals equals the pure step from the same state with those goals
    env = AirHockeyGoalGym(goals="uniform")
    gp = env.params
    step = jax.jit(lambda s, a: ENV.step(None, s, a, gp)[2])
    others = np.float32([[0.0, 0.0], [0.7, 1.0], [-0.3, -1.0], [0.9, 0.0]])
    total = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            before, a = env.state, env.teacher_action()
            obs, r, te, tr, info = env.step(a)
            done = te or tr
            assert r == pytest.approx(float(step(before, a)), rel=1e-6, abs=1e-6)
            assert r == float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
            total += 1
        assert info["strike"] and info["is_success"]
        priced = env.compute_reward(np.stack([obs["achieved_goal"]] * 4), others,
                                    np.array([info] * 4))
        pure = [float(step(before.replace(goal=jnp.asarray(g)), a)) for g in others]
        np.testing.assert_allclose(priced, pure, rtol=1e-6)
        assert len(set(priced.tolist())) == 4  # the goals price the strike differently
    assert total > 100


def test_the_teacher_scores_a_bank_goal_from_a_hand_picked_layout():
    # the puck on the centre line: each bank off its wall, within a quarter of a unit of the
    # target (its aim pays SKILL_PRECISION per unit of miss inside the reward's flat window)
    env = AirHockeyGoalGym()
    for skill, y in (("bank_plus", 0.5), ("bank_minus", -0.5), ("direct", 0.6)):
        env.reset(seed=0, options={"puck_xy": (-5.0, 0.0), "goal": (skill, y)})
        done = False
        while not done:
            obs, r, te, tr, info = env.step(env.teacher_action())
            done = te or tr
        bank = {"direct": 0.0, "bank_plus": 1.0, "bank_minus": -1.0}[skill]
        assert info["goal"] and info["first_wall"] == bank and info["is_success"]
        assert abs(info["cross_y"] - y) <= 0.25, skill


def test_gymnasiums_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make("gdqn_jax/AirHockeyGoal-v0").unwrapped, skip_render_check=True)


@pytest.mark.parametrize("spec, match", [
    ("fixed:direct:1.5", "outside the goal mouth"),
    ("fixed:lob:0", "unknown skill 'lob'"),
    ("skill:", "unknown skill ''"),
    ("uniform:direct,spin", "unknown skill 'spin'"),
    ("fixed:direct:x", "'x' is not a number"),
    ("gaussian", "unknown goal distribution 'gaussian'"),
])
def test_a_bad_goal_distribution_is_refused_naming_it(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_goals(spec, P)
    with pytest.raises(ValueError, match=match):
        gymnasium.make("gdqn_jax/AirHockeyGoal-v0", goals=spec)


def test_a_malformed_distribution_or_goal_is_refused_naming_it():
    bad = goal_distribution(P, "uniform").replace(probs=jnp.float32([0.5, 0.6, 0.0]))
    with pytest.raises(ValueError, match="GoalDistribution.probs"):
        gdqn_jax.make("AirHockeyGoal-v0", goals=bad)
    with pytest.raises(ValueError, match="goals= and goal_reward= are for AirHockeyGoal-v0"):
        gdqn_jax.make("AirHockeyStrike-v0", goals="uniform")
    env = AirHockeyGoalGym()
    for goal, match in (((0.0, 2.0), "bank = 2"), (("direct", -1.2), "outside the goal mouth"),
                        (("rebound", 0.0), "unknown skill"), ((1.0,), "expected two")):
        with pytest.raises(ValueError, match=match):
            env.reset(options={"goal": goal})
    with pytest.raises(ValueError, match="copy_info_dict=True"):
        env.compute_reward(np.zeros((2, 2)), np.zeros((2, 2)), [{}, {}])


def test_with_goal_sets_the_target_and_the_bank():
    p = with_goal(P, jnp.float32([0.25, -1.0]))
    assert float(p.target_y) == 0.25 and float(p.bank) == -1.0
    assert float(p.x_max) == float(P.x_max)
    # a direct goal is coded straight under the skill's reward, 0 (any path) under the paper's
    assert float(with_goal(P, jnp.float32([0.25, 0.0])).bank) == 2.0
    assert float(with_goal(P, jnp.float32([0.25, 0.0]), goals.ANY_PATH).bank) == 0.0
    assert float(with_goal(P, jnp.float32([0.25, 1.0]), goals.ANY_PATH).bank) == 1.0


@pytest.mark.parametrize("name", ["paper", "straight", "", 2, None])
def test_an_unknown_goal_reward_is_refused_naming_it(name):
    with pytest.raises(ValueError, match="unknown goal reward"):
        goals.reward_code(name)
    with pytest.raises(ValueError, match="unknown goal reward"):
        AirHockeyGoalGym(goal_reward=name)
    with pytest.raises(ValueError, match="unknown goal reward"):
        gdqn_jax.make("AirHockeyGoal-v0", goal_reward=name if name is not None else "none")
