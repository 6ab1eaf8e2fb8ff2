"""The goal-conditioned striker (TrainConfig.task.goals, agents/skills.py, goal_eval.py): its
inputs by hand, its DAgger labels against the skill teacher called afresh, and a run folder
whose loaded policy replays the run's per-skill evaluation."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import goal_eval, runs, skill_values
from gdqn_jax.agents import learned_aim, skills
from gdqn_jax.agents.common import make_env
from gdqn_jax.agents.features import make_features
from gdqn_jax.agents.gdqn import make_components, sample_batch
from gdqn_jax.cli import main
from gdqn_jax.env import goals
from gdqn_jax.env.params import make_params
from gdqn_jax.env.rollout import record_plan
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.oracle.results import goal_pairs
from gdqn_jax.policy import candidate_goals, choose_skill, load_policy, play, skill_return
from gdqn_jax.teachers import skill_teacher_action

P = make_params("paper")


@pytest.fixture
def small_fit(monkeypatch):
    # the subject is the trainer, not the fit (16,384 pucks, 4,000 steps by default)
    for name, value in (("FIT_PUCKS", 64), ("FIT_STEPS", 20), ("FIT_BATCH", 16)):
        monkeypatch.setattr(learned_aim, name, value)


def test_the_goal_input_by_hand():
    # the scoring band is |y| <= goal_half_width - puck_radius = 1
    g = skills.goal_input(jnp.float32([[0.5, 0.0], [-1.0, 1.0], [0.25, -1.0]]), P)
    np.testing.assert_allclose(g, [[0.5, 1, 0, 0], [-1.0, 0, 1, 0], [0.25, 0, 0, 1]])


def test_goal_features_are_the_striking_envs_under_the_goal_then_the_goal():
    obs = jnp.float32([-15.0, 1.0, 2.0, -3.0, -5.0, 0.0, 2.5, 0.0])
    feats = skills.goal_features("geom", P)
    centre = feats(jnp.concatenate([obs, jnp.zeros(2)]))
    np.testing.assert_array_equal(centre[:-4], make_features("geom", P)(obs))
    # a bank off +y aimed at y_g = 0.5: the unit vector from the puck to the target points at
    # the target's mirror image across the wall's bounce line y = 9, (20, 17.5)
    bank = feats(jnp.concatenate([obs, jnp.float32([0.5, 1.0])]))
    u = np.float32([25.0, 15.0]) / np.hypot(25.0, 15.0)
    base = 8 + 2  # the scaled observation, then the puck relative to the mallet
    np.testing.assert_allclose(bank[base:base + 2], u, rtol=1e-6)
    with pytest.raises(ValueError, match="goal-conditioned run takes features"):
        skills.goal_features("aim", P)


SETS = ["goals=uniform", "features=learned_aim", "teacher=aimed", "imitation=every",
        "aim_goal_bonus=100", "num_envs=2", "chunk_steps=120", "buffer_size=240",
        "batch_size=240", "learning_starts=240", "hidden=16,16", "num_eval_layouts=2",
        "max_steps_in_episode=60", "eps_p=0.5"]


@pytest.fixture(scope="module")
def goal_run(tmp_path_factory):
    """A small goal run through the command line (two tables, half the episodes guided, DAgger
    labels, its per-skill evaluation over two
    pairs per skill), 240 env steps that fill its buffer (a batch would be the whole buffer:
    it learns nothing). Its folder, components and train state."""
    from gdqn_jax.runner import RunSpec, build

    mp = pytest.MonkeyPatch()
    for name, value in (("FIT_PUCKS", 64), ("FIT_STEPS", 20), ("FIT_BATCH", 16)):
        mp.setattr(learned_aim, name, value)
    mp.setattr(goal_eval, "NUM_PER_SKILL", 2)
    out = tmp_path_factory.mktemp("goal") / "run"
    assert main(["train", "--total-steps", "240", *[a for s in SETS for a in ("--set", s)],
                 "--no-progress", "--no-gif", "--no-plot", "--out", str(out)]) == 0
    spec = RunSpec.from_json(runs.read_json(out / "config.json"))
    prog = build(spec)
    template = prog["init"](prog["keys"], prog["hparams"])  # (compiled by the run: cached)
    ts = jax.tree.map(lambda x: x[0], runs.load_checkpoint(out, template)[0])
    env, params = make_env(spec.config)
    yield out, make_components(spec.config, env, params), ts
    mp.undo()


@pytest.mark.integration
def test_labels_on_every_stored_step_are_the_skill_teachers_of_its_goal(goal_run):
    # imitation=every: each stored row is the goal env's observation, its label the skill
    # teacher's action for that state and goal, called here afresh (its own aim search)
    _, _, ts = goal_run
    data = ts.buffer.data
    obs, label, guided, done = (np.asarray(x) for x in (
        data.obs, data.teacher, data.guided, data.terminated))
    assert obs.shape == (240, 10)
    fresh = jax.jit(jax.vmap(lambda o: skill_teacher_action(
        state_from_obs(o[:8]), goals.with_goal(P, o[8:]), 100.0)))(obs)
    np.testing.assert_array_equal(label, np.asarray(fresh))
    assert guided.any() and (~guided).any() and done.any()
    # more than one goal, and each table's goal fixed within its episode: a row's goal is its
    # table's next row's (2 rows on) unless the episode ended between them
    assert len({tuple(g) for g in obs[:, 8:].tolist()}) > 2
    for t in range(0, 236, 2):
        for k in range(2):
            if not done[t + k]:
                np.testing.assert_array_equal(obs[t + k, 8:], obs[t + 2 + k, 8:])


@pytest.mark.integration
def test_mirror_prob_turns_the_sampled_rows_over(goal_run):
    # mirror_prob=1: the batch is the plain batch of the same draw (the key's first half), every
    # row turned over by skills.mirror_rows (the mirror hook on the components)
    from gdqn_jax.agents import gdqn

    _, comps, ts = goal_run
    mirrored = gdqn.make_components(comps.config.with_settings(mirror_prob=1.0), comps.env,
                                    comps.env_params)
    key = jax.random.key(9)
    got, disc = jax.jit(lambda b, k: sample_batch(mirrored, b, k, 0.99))(ts.buffer, key)
    plain, disc0 = jax.jit(lambda b, k: sample_batch(comps, b, k, 0.99))(
        ts.buffer, jax.random.split(key)[0])
    want = skills.mirror_rows(plain, jnp.ones(plain.reward.shape, bool))
    assert not np.array_equal(np.asarray(got.obs), np.asarray(plain.obs))
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(disc, disc0)


def test_bad_goal_settings_exit_2_naming_them(tmp_path, capsys):
    for sets, match in ((["goals=fixed:direct:3"], "outside the goal mouth"),
                        (["goals=uniform", "features=aim"], "goal-conditioned run takes one of"),
                        (["goals=uniform", "teacher=oracle"], "skill teacher"),
                        (["goals=spin"], "unknown goal distribution 'spin'")):
        out = tmp_path / "run"
        assert main(["train", "--total-steps", "200", "--set", "chunk_steps=100",
                     *[a for s in sets for a in ("--set", s)], "--no-progress",
                     "--out", str(out)]) == 2
        assert match in capsys.readouterr().err
        assert not out.exists()


@pytest.mark.integration
def test_a_goal_run_folder_loads_and_replays_its_per_skill_evaluation(goal_run):
    out = goal_run[0]
    row = runs.read_csv(out / "metrics.csv")[-1]
    pol = gdqn_jax.load_policy(out)
    params = make_params("paper", max_steps_in_episode=60)
    for split in goal_eval.GOAL_SPLITS:
        layouts, gs = goal_pairs(params, split, 2)
        for skill in goals.SKILLS:
            names = [n for n in layouts if n.endswith("/" + skill)]
            played = [play(pol, layouts[n], goal=gs[n]) for n in names]
            rets = np.float32([p.ret for p in played])
            tag = f"goal_{split}_{skill}"
            assert float(np.mean(rets)) == pytest.approx(float(row[f"return_{tag}"]),
                                                         rel=1e-5, abs=1e-3)
            wins = [p.goal and float(p.episode.infos[-1]["first_wall"]) == gs[n][1]
                    for p, n in zip(played, names, strict=True)]
            assert float(np.mean(wins)) == pytest.approx(float(row[f"success_{tag}"]))
    # an env override leaves the shipped oracle out: no optimality columns filled
    assert row["optimality_goal_eval_direct"] == ""
    with pytest.raises(ValueError, match="outside the goal mouth"):
        play(pol, layouts[names[0]], goal=("direct", 1.5))
    # the chooser: of its 15 candidates (3 skills x 5 targets), the goal of highest greedy value
    obs = jnp.float32([-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, 2.0, 0.0])
    cands = candidate_goals(params)
    assert cands.shape == (15, 2) and set(np.asarray(cands[:, 1]).tolist()) == {0.0, 1.0, -1.0}
    values = [float(np.max(pol.q(jnp.concatenate([obs, g])))) for g in cands]
    np.testing.assert_array_equal(choose_skill(pol, obs, value="q"),
                                  cands[int(np.argmax(values))])
    # value="rollout": the greedy episode towards each goal, simulated and scored by the
    # striking env's reward; from a layout's first state it is the played episode's return
    # under that reward, and the chooser takes the best
    xy = (-5.0, 2.0)
    rets = jax.jit(jax.vmap(lambda g: skill_return(pol, obs, g)))(cands)
    for i in (0, 7, 12):
        ep = play(pol, xy, goal=np.asarray(cands[i])).episode
        assert float(rets[i]) == pytest.approx(record_plan(params, xy, ep.actions).ret,
                                               rel=1e-5, abs=1e-3)
    np.testing.assert_array_equal(jax.jit(lambda o: choose_skill(pol, o, value="rollout"))(obs),
                                  cands[int(np.argmax(np.asarray(rets)))])
    with pytest.raises(ValueError, match="value 'v' must be one of"):
        choose_skill(pol, obs, value="v")


@pytest.mark.integration
def test_the_fitted_chooser_learns_which_goal_pays_where(goal_run, monkeypatch):
    # the flights start from each puck's reset (the mallet at home), the state of a layout's
    # first observation
    pol = load_policy(goal_run[0])
    params = pol.env_params.env
    np.testing.assert_array_equal(
        np.asarray(skill_values.reset_observation(jnp.float32([-5.0, 2.0]), params)),
        [-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, 2.0, 0.0])
    # and each is the played episode towards its goal, scored by the striking env's reward
    cands = np.asarray(candidate_goals(params))
    flown = jax.jit(lambda p: skill_values.flown_skill_returns(pol, p, cands[[0, 7, 12]]))(
        jnp.float32([[-5.0, 2.0]]))
    for j, i in enumerate((0, 7, 12)):
        ep = play(pol, (-5.0, 2.0), goal=cands[i]).episode
        assert float(flown[0, j]) == pytest.approx(
            record_plan(params, (-5.0, 2.0), ep.actions).ret, rel=1e-5, abs=1e-3)
    # a scripted landscape of flown returns: the bank off +y pays on the +y half of the spawn
    # box, the bank off -y on the other, every other goal less, and the direct one least
    plus = int(np.flatnonzero((cands[:, 0] == 0.0) & (cands[:, 1] == 1.0))[0])
    minus = int(np.flatnonzero((cands[:, 0] == 0.0) & (cands[:, 1] == -1.0))[0])

    def scripted(policy, pucks, goals):
        y = pucks[:, 1:2]
        ret = 400.0 - 50.0 * (goals[None, :, 1] == 0.0)
        return ret + 200.0 * jnp.where(y > 0, jnp.arange(len(goals)) == plus,
                                       jnp.arange(len(goals)) == minus)

    monkeypatch.setattr(skill_values, "flown_skill_returns", scripted)
    # held out: pucks off the border between the halves
    xs, ys = np.meshgrid(np.linspace(-11.0, -1.5, 5), [-4.5, -3.0, -1.5, 1.5, 3.0, 4.5])
    for kw in (dict(kind="net", num_pucks=512, steps=1500), dict(kind="memory", num_pucks=512,
                                                                    k=4)):
        values = skill_values.fit_skill_values(pol, jax.random.key(0), **kw)
        np.testing.assert_array_equal(values.goals, cands)
        for x, y in zip(xs.ravel(), ys.ravel(), strict=True):
            obs = skill_values.reset_observation(jnp.float32([x, y]), params)
            pred = np.asarray(values.returns(obs, params))
            best = plus if y > 0 else minus
            np.testing.assert_allclose(pred[best], 600.0, atol=25.0)
            np.testing.assert_array_equal(
                jax.jit(lambda o, v=values: choose_skill(pol, o, value="fitted", values=v))(obs),
                cands[best])
    # bad input, named
    obs = skill_values.reset_observation(jnp.float32([-5.0, 2.0]), params)
    with pytest.raises(ValueError, match="no value head"):
        choose_skill(pol, obs, value="fitted")
    with pytest.raises(ValueError, match="values= is the value head's"):
        choose_skill(pol, obs, value="q", values=values)
    with pytest.raises(ValueError, match="leave candidates None"):
        choose_skill(pol, obs, cands[:3], value="fitted", values=values)
    for name, kw in (("num_pucks", dict(num_pucks=0)), ("steps", dict(steps=-1))):
        with pytest.raises(ValueError, match=f"{name} = "):
            skill_values.fit_skill_values(pol, jax.random.key(0), **kw)
    plain = load_policy(Path(__file__).parents[1] / "data" / "tiny_gdqn", seed=0)
    with pytest.raises(ValueError, match="not trained with goals"):
        skill_values.fit_skill_values(plain, jax.random.key(0))


@pytest.mark.integration
def test_the_value_head_is_kept_beside_the_checkpoint_and_the_default_chooser_ranks_by_it(
        goal_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(goal_run[0], run)
    before = sorted(p.name for p in run.iterdir())
    # bad input writes nothing: a count below 1, a folder that is no goal run, no folder
    tiny = Path(__file__).parents[1] / "data" / "tiny_gdqn"
    assert main(["skill-values", str(run), "--pucks", "0"]) == 2
    assert main(["skill-values", str(tiny), "--seed", "0"]) == 2
    assert "not a goal-conditioned run" in capsys.readouterr().err
    assert main(["skill-values", str(tmp_path / "none")]) == 2
    assert sorted(p.name for p in run.iterdir()) == before
    assert not list(tiny.glob("skill_values*"))
    # fitted and kept: load_policy reads it, and the default chooser is its argmax
    assert main(["skill-values", str(run), "--pucks", "32", "--steps", "20", "--key", "3"]) == 0
    path = skill_values.values_path(run, 0, 0)
    assert path.is_file()
    pol = load_policy(run)
    values = pol.skill_values
    np.testing.assert_array_equal(values.goals, candidate_goals(pol.env_params.env))
    assert isinstance(values, skill_values.SkillMemory) and values.k == skill_values.MEMORY_K
    again = skill_values.fit_skill_values(load_policy(run, with_values=False), jax.random.key(3),
                                          num_pucks=32)
    np.testing.assert_array_equal(values.pucks, again.pucks)
    np.testing.assert_array_equal(values.table, again.table)
    obs = skill_values.reset_observation(jnp.float32([-5.0, 2.0]), pol.env_params.env)
    np.testing.assert_array_equal(
        choose_skill(pol, obs), values.goals[int(np.argmax(values.returns(obs, P)))])
    # the net kind is kept and read back too
    assert main(["skill-values", str(run), "--kind", "net", "--pucks", "32", "--steps", "20"]) == 0
    net = load_policy(run).skill_values
    assert isinstance(net, skill_values.SkillValues)
    np.testing.assert_array_equal(net.goals, values.goals)
    # a head fitted to another checkpoint is refused, naming the command that fits it again
    from flax import serialization

    record = serialization.msgpack_restore(path.read_bytes())
    record["env_steps"] = 120
    path.write_bytes(serialization.msgpack_serialize(record))
    with pytest.raises(runs.RunFolderError, match="fit it again with `gdqn-jax skill-values"):
        load_policy(run)
    assert load_policy(run, with_values=False).skill_values is None


def test_a_runs_per_skill_ruler_is_the_goal_oracle_of_its_reward_setting():
    # the skill's files and the any-path files share their bank plans, so only the direct
    # skill's ruler moves with the setting; and the trainer's reward follows the setting
    skill = goal_eval.goal_oracle_means(P, "paper", True, "skill")
    anyp = goal_eval.goal_oracle_means(P, "paper", True, "any")
    assert set(skill) == set(anyp) == {(s, k) for s in goal_eval.GOAL_SPLITS
                                       for k in goals.SKILLS}
    for split in goal_eval.GOAL_SPLITS:
        assert skill[(split, "bank_plus")] == anyp[(split, "bank_plus")]
        assert skill[(split, "bank_minus")] == anyp[(split, "bank_minus")]
        assert skill[(split, "direct")] < anyp[(split, "direct")]  # the straight strike pays less
    assert goal_eval.goal_layouts("eval", "any") == "goals_any_eval"
    from gdqn_jax.agents.config import TrainConfig

    for reward, code in (("any", goals.ANY_PATH), ("skill", goals.SKILL_REWARD)):
        _, params = make_env(TrainConfig.from_settings(goals="uniform", goal_reward=reward))
        assert int(params.reward) == code
