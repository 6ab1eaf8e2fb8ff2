"""The oracle planner: hand-solvable strikes, exact replays, determinism, batching, the bound and
the command line. One small planner config is compiled once (for batches of 3) and shared."""

import dataclasses
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import oracle
from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.env.params import make_params
from gdqn_jax.evaluate import FIXED_NAMES
from gdqn_jax.oracle.bound import _max_speed_from
from gdqn_jax.runner import _eval_set, default_oracle_random

PRESET = "paper"
# Only fields the command line sets, so `main` below reuses this compilation.
SMALL = dict(samples=96, elites=12, profile_iterations=6, iterations=2, polish=6, restarts=2)
CLI_SMALL = ["--samples", "96", "--elites", "12", "--profile-iterations", "6", "--iterations",
             "2", "--polish", "6", "--restarts", "2"]
NO_OP = oracle.NO_OP
FULL_X = 4 * 5 + 2  # grid action (+a_max, 0): level index 4 on x, 2 (zero) on y


@pytest.fixture(scope="module")
def setup():
    env, params = gdqn_jax.make("AirHockeyStrike-v0", preset=PRESET)
    layouts = gdqn_jax.fixed_layouts(PRESET)
    names = list(layouts)
    xy = jnp.asarray([layouts[n] for n in names], jnp.float32)
    planner = oracle.make_planner(env, params, oracle.OracleConfig(**SMALL))
    result = jax.device_get(planner(jax.random.key(0), params, xy))
    return dict(env=env, params=params, names=names, xy=xy, planner=planner, result=result)


def _row(result, i):
    return jax.tree.map(lambda a: np.asarray(a)[i], result)


def _hand_middle(params, puck_xy):
    """The best direct strike from the middle layout, by brute force over the one-parameter
    family "full thrust along x for k steps, then coast" (k = 0 .. H)."""
    horizon = int(params.max_steps_in_episode)
    best = -math.inf
    for k in range(0, 40):
        plan = [FULL_X] * k + [NO_OP] * (horizon - k)
        rep = oracle.replay(params, puck_xy, plan)
        best = max(best, rep.ret)
    return best


@pytest.fixture(scope="module")
def hand_middle(setup):
    """The brute-force solution from the middle layout (40 replays), for the tests that use it."""
    return _hand_middle(setup["params"], setup["xy"][setup["names"].index("middle")])


def test_finds_a_goal_within_one_percent_of_the_hand_solution(setup, hand_middle):
    i = setup["names"].index("middle")
    assert setup["names"][i] == "middle" and tuple(setup["xy"][i].tolist()) == (-5.0, 0.0)
    row = _row(setup["result"], i)
    assert bool(row.goal)
    assert float(row.best_return) >= 0.99 * hand_middle
    # Full thrust for k >= 20 steps is the same strike (the speed saturates): about 531.5.
    assert 520.0 < hand_middle < 540.0


def test_reported_return_is_the_replayed_return(setup):
    for i, name in enumerate(setup["names"]):
        row = _row(setup["result"], i)
        steps = int(row.steps)
        rep = oracle.replay(setup["params"], setup["xy"][i], np.asarray(row.actions)[:steps])
        assert rep.steps == steps, name
        assert rep.ret == pytest.approx(float(row.best_return), rel=1e-6, abs=1e-4), name
        assert rep.goal == bool(row.goal) and rep.strike == bool(row.strike), name
    # A plain loop over the un-jitted env.step gives the same return (float32 sum).
    for i, name in enumerate(setup["names"][1:2], start=1):
        row = _row(setup["result"], i)
        steps = int(row.steps)
        _, state = setup["env"].reset_at(setup["params"], setup["xy"][i])
        total = np.float32(0.0)
        for a in np.asarray(row.actions)[:steps]:
            _, state, r, term, trunc, _ = setup["env"].step(None, state, int(a), setup["params"])
            total = np.float32(total + np.float32(r))
        assert float(total) == pytest.approx(float(row.best_return), rel=1e-6, abs=1e-4), name


def test_never_worse_than_the_teacher_and_better_where_the_teacher_is_poor(setup):
    res = setup["result"]
    assert np.all(res.best_return >= res.teacher_return)
    left = setup["names"].index("left")
    # The teacher's projected heading zig-zags from the left layout (about 385).
    assert float(res.best_return[left]) > float(res.teacher_return[left]) + 50.0
    assert np.all(np.diff(res.history, axis=-1) >= 0)  # the best never decreases


@pytest.mark.integration
def test_same_key_same_plan_and_batching_does_not_change_a_plan(setup):
    planner, params, xy, res = setup["planner"], setup["params"], setup["xy"], setup["result"]
    again = jax.device_get(planner(jax.random.key(0), params, xy))
    np.testing.assert_array_equal(again.actions, res.actions)
    np.testing.assert_array_equal(again.best_return, res.best_return)
    # Each layout planned in a batch of its own copies equals it planned among the others.
    for i in range(xy.shape[0]):
        alone = jax.device_get(planner(jax.random.key(0), params, jnp.stack([xy[i]] * 3)))
        for j in range(3):
            np.testing.assert_array_equal(alone.actions[j], res.actions[i])
            assert alone.best_return[j] == res.best_return[i]
    other = jax.device_get(planner(jax.random.key(1), params, xy))
    assert not np.array_equal(other.actions, res.actions)


def test_upper_bound_inverts_the_distance_to_speed_map_and_bounds_every_return(setup,
                                                                               hand_middle):
    params = setup["params"]
    # From rest, 20 steps of full thrust reach 10 = v_max after T sum_m (10 - m T a)+ = 4.75.
    speeds = _max_speed_from(jnp.asarray([0.0, 4.75, 4.7, 100.0]), params)
    np.testing.assert_allclose(np.asarray(speeds)[[0, 1, 3]], [0.5, 10.0, 10.0], atol=1e-5)
    assert float(speeds[2]) < 10.0
    horizon = int(params.max_steps_in_episode)
    bounds = jax.jit(jax.vmap(lambda p: oracle.strike_upper_bound(params, p, horizon, 1 << 14)))(
        setup["xy"])
    assert np.all(np.asarray(bounds.value) >= setup["result"].best_return)
    # ...and it is a bound that says something: no strike pays more than r_c + c + V^2 - r_time
    # with V = (1 + e) |v| at most 1.99 * 10 sqrt(2) (both axes at top speed): 941.52
    ceiling = 50.0 + 100.0 + (1.99 * 10.0 * math.sqrt(2.0)) ** 2 - 0.5
    assert ceiling == pytest.approx(941.52)
    assert np.all(np.asarray(bounds.value) <= ceiling)
    assert np.all(np.asarray(bounds.steps) >= 2)  # the mallet needs steps to reach any puck
    assert setup["names"][1] == "middle"
    assert float(bounds.value[1]) >= hand_middle


def test_command_line_writes_the_oracle_file(setup, tmp_path):
    out = tmp_path / "sub" / "oracle.json"
    assert oracle.main(["--layouts", "fixed", "--out", str(out), "--no-bound", "--quiet",
                        *CLI_SMALL]) == 0
    data = json.loads(out.read_text())
    assert [e["name"] for e in data["layouts"]] == ["left", "middle", "right"]
    best = oracle.load_oracle(out)
    np.testing.assert_allclose([best[n] for n in setup["names"]], setup["result"].best_return,
                               rtol=1e-6)
    for e in data["layouts"]:
        assert len(e["actions"]) == e["steps"]
        assert oracle.replay(setup["params"], e["puck_xy"], e["actions"]).ret == e["best_return"]
    assert data["timing"]["env_steps_per_layout"] > 0 and data["preset"] == PRESET
    ratio = oracle.optimality({"left": best["left"] / 2, "middle": best["middle"]}, best)
    assert ratio["left"] == pytest.approx(0.5) and ratio["middle"] == pytest.approx(1.0)
    assert ratio["mean"] == pytest.approx(0.75)


def test_random_layouts_are_named_and_drawn_from_the_spawn_box(setup, tmp_path):
    out = tmp_path / "random.json"
    assert oracle.main(["--layouts", "random", "--num-random", "3", "--seed", "4", "--out",
                        str(out), "--no-bound", "--quiet", *CLI_SMALL]) == 0
    data = oracle.read_oracle(out)
    assert [e["name"] for e in data["layouts"]] == ["random_000", "random_001", "random_002"]
    p = setup["params"]
    for e in data["layouts"]:
        x, y = e["puck_xy"]
        assert float(p.spawn_x_lo) <= x <= float(p.spawn_x_hi)
        assert float(p.spawn_y_lo) <= y <= float(p.spawn_y_hi)
        assert e["best_return"] >= e["teacher_return"]


@pytest.mark.integration
def test_continuous_plans_replay_exactly_and_beat_both_teachers(setup):
    env, params = setup["env"], setup["params"]
    config = oracle.OracleConfig(samples=64, elites=8, profile_iterations=3, iterations=3,
                                 polish=3, restarts=1, continuous=True, init_std=0.1)
    xy = setup["xy"][:1]  # left: the grid teacher zig-zags there
    res = jax.device_get(oracle.make_planner(env, params, config)(jax.random.key(0), params, xy))
    steps = int(res.steps[0])
    actions = np.asarray(res.actions[0])[:steps]
    assert actions.shape == (steps, 2) and np.all(np.abs(actions) <= float(params.max_accel))
    rep = oracle.replay(params, xy[0], actions)
    assert rep.ret == pytest.approx(float(res.best_return[0]), rel=1e-6, abs=1e-4)
    horizon = int(params.max_steps_in_episode)
    smooth = oracle.replay(params, xy[0], oracle.teacher_plan(env, params, xy[0], horizon, True))
    assert float(res.best_return[0]) >= max(float(res.teacher_return[0]), smooth.ret)


@pytest.mark.parametrize("argv, message", [
    (["--layouts", "sideways"], "invalid choice"),
    (["--layouts", "fixed", "--samples", "0"], "samples"),
    (["--layouts", "fixed", "--num-random", "4"], "--num-random"),
    (["--layouts", "random", "--num-random", "0"], "random layouts"),
    (["--layouts", "fixed", "--preset", "moon"], "invalid choice"),
    (["--layouts", "fixed", "--elites", "500", "--samples", "10"], "elites"),
    (["--layouts", "fixed", "--seed", "-1"], "--seed"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "oracle.json"
    assert oracle.main([*argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_load_oracle_rejects_a_file_without_layouts(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "paper"}))
    with pytest.raises(ValueError, match="layouts"):
        oracle.load_oracle(bad)
    with pytest.raises(ValueError, match="does not exist"):
        oracle.load_oracle(tmp_path / "missing.json")


def test_config_rejects_bad_values_by_name():
    with pytest.raises(ValueError, match="restarts"):
        oracle.OracleConfig(restarts=0)
    with pytest.raises(ValueError, match="smoothing"):
        oracle.OracleConfig(smoothing=1.5)
    with pytest.raises(ValueError, match="iterations"):
        oracle.OracleConfig(iterations=0, polish=0, profile_iterations=0)


ALL_SHIPPED = sorted((Path(oracle.__file__).parent / "data").glob("*.json"))
# the goal-conditioned task's (layout, goal) files: PRESET_goals_SPLIT.json (the skill's reward)
# and PRESET_goals_any_SPLIT.json (the paper's any-path reward), checked apart
GOAL_FILES = [p for p in ALL_SHIPPED if "_goals_" in p.stem]
SHIPPED = [p for p in ALL_SHIPPED if p not in GOAL_FILES]


def _shipped_eval_set(preset):
    """The random and fixed evaluation layouts a run of the unmodified preset evaluates on, made
    by the runner's own function with the TrainConfig defaults (256 layouts, eval_seed 2024)."""
    plain = TrainConfig.from_settings(preset=preset)
    return _eval_set(preset, (), plain.evaluation.num_eval_layouts, plain.evaluation.eval_seed)


def test_every_shipped_oracle_file_is_a_fixed_an_eval_or_a_validation_one():
    kinds = {p.stem.rsplit("_", 1)[1] for p in SHIPPED}
    assert kinds <= {"fixed", "eval", "validation"}, SHIPPED  # a new kind would go unchecked
    assert {"paper_fixed", "paper_eval", "paper_validation"} <= {p.stem for p in SHIPPED}


@pytest.mark.parametrize("path", [p for p in SHIPPED if p.stem.endswith("_validation")],
                         ids=lambda p: p.stem)
def test_a_shipped_validation_oracle_planned_the_validation_layouts(path):
    """Settings are chosen on the validation layouts: the file must hold exactly the first K of
    them, float32-exact, none of them an evaluation layout, planned as the evaluation's were."""
    from gdqn_jax.oracle.results import VALIDATION_SEED, validation_layouts

    preset = path.stem[:-len("_validation")]
    data = oracle.read_oracle(path)
    assert data["preset"] == preset and data["settings"]["layouts"] == "validation"
    entries = data["layouts"]
    k = len(entries)
    assert k >= 64 and VALIDATION_SEED != TrainConfig().evaluation.eval_seed
    drawn = validation_layouts(make_params(preset), k)
    assert [e["name"] for e in entries] == list(drawn)
    np.testing.assert_array_equal(np.asarray([e["puck_xy"] for e in entries], np.float32),
                                  np.asarray(list(drawn.values()), np.float32))
    evals = {tuple(xy) for xy in np.asarray(_shipped_eval_set(preset).random_layouts)}
    assert not evals & {tuple(np.float32(e["puck_xy"])) for e in entries}
    plain = oracle.read_oracle(path.with_name(f"{preset}_eval.json"))["settings"]
    same = {k: v for k, v in plain.items()
            if k not in ("layouts", "eval_seed", "backend", "device", "jax")}
    assert {k: data["settings"][k] for k in same} == same  # the same search


@pytest.mark.parametrize("path", [p for p in SHIPPED if p.stem.endswith("_eval")],
                         ids=lambda p: p.stem)
def test_a_shipped_random_layout_oracle_planned_the_evaluations_own_layouts(path):
    """The runner reports optimality_random over the first K random evaluation layouts as the
    file's mean best return (default_oracle_random): the file's layouts must be those K, in
    order, to float32 exactness."""
    preset = path.stem[:-len("_eval")]
    data = oracle.read_oracle(path)
    assert data["preset"] == preset and data["settings"]["layouts"] == "eval"
    entries = data["layouts"]
    k = len(entries)
    assert [e["name"] for e in entries] == [f"eval_{i:03d}" for i in range(k)]
    drawn = np.asarray(_shipped_eval_set(preset).random_layouts)
    assert drawn.dtype == np.float32 and 1 <= k <= drawn.shape[0]
    np.testing.assert_array_equal(
        np.asarray([e["puck_xy"] for e in entries], np.float32), drawn[:k],
        err_msg=f"{path.name}: its layouts are not the first {k} random evaluation layouts; "
                f"rerun `gdqn-jax oracle --layouts eval --num-random {k}`")
    assert default_oracle_random(TrainConfig.from_settings(preset=preset))["count"] == k


@pytest.mark.parametrize("path", [p for p in SHIPPED if p.stem.endswith("_fixed")],
                         ids=lambda p: p.stem)
def test_a_shipped_fixed_layout_oracle_planned_the_fixed_layouts(path):
    preset = path.stem[:-len("_fixed")]
    data = oracle.read_oracle(path)
    assert data["preset"] == preset and data["settings"]["layouts"] == "fixed"
    assert [e["name"] for e in data["layouts"]] == list(FIXED_NAMES)
    got = np.asarray([e["puck_xy"] for e in data["layouts"]])
    want = gdqn_jax.fixed_layouts(preset)
    np.testing.assert_array_equal(got, [want[n] for n in FIXED_NAMES],
                                  err_msg=f"{path.name}: not the preset's fixed layouts")
    # and the evaluation's, in float32 as it rolls them out
    np.testing.assert_array_equal(got.astype(np.float32),
                                  np.asarray(_shipped_eval_set(preset).fixed_layouts),
                                  err_msg=f"{path.name}: not the evaluation's fixed layouts")


def test_the_goal_oracle_files_are_shipped_for_both_splits_and_rewards():
    assert {p.stem for p in GOAL_FILES} == {"paper_goals_eval", "paper_goals_validation",
                                            "paper_goals_any_eval", "paper_goals_any_validation"}


@pytest.mark.parametrize("path", GOAL_FILES, ids=lambda p: p.stem)
def test_a_shipped_goal_oracle_planned_the_goal_pairs_and_its_plans_replay(path):
    """The goal runs' optimality per skill divides by these files' mean best returns: each must
    hold the split's pairs (`goal_pairs`: its first 64 layouts under each skill, a drawn
    target), in order, float32-exact, planned with the oracle's default search under the reward
    setting its name and settings give; a sample of its plans replays to its best return under
    the pair's goal and that reward."""
    from gdqn_jax.env.goals import SKILLS, with_goal
    from gdqn_jax.goal_eval import goal_layouts
    from gdqn_jax.oracle.planner import OracleConfig
    from gdqn_jax.oracle.results import goal_pairs

    split = path.stem.rsplit("_", 1)[1]
    data = oracle.read_oracle(path)
    reward = data["settings"]["goal_reward"]
    assert data["settings"]["layouts"] == goal_layouts(split, reward)
    assert path.stem == f"paper_{goal_layouts(split, reward)}"
    params = make_params("paper")
    entries = data["layouts"]
    layouts, goals = goal_pairs(params, split, len(entries) // 3)
    assert len(entries) == 3 * 64 and [e["name"] for e in entries] == list(layouts)
    np.testing.assert_array_equal(np.float32([e["puck_xy"] for e in entries]),
                                  np.float32(list(layouts.values())))
    np.testing.assert_array_equal(np.float32([e["target"] for e in entries]),
                                  np.float32(list(goals.values())))
    assert [e["skill"] for e in entries] == [n.split("/")[1] for n in layouts]
    assert {e["skill"] for e in entries} == set(SKILLS)
    search = {k: v for k, v in data["settings"].items() if k in OracleConfig.__dataclass_fields__}
    assert search == dataclasses.asdict(OracleConfig())
    code = 0 if reward == "skill" else 1
    for e in entries[::24] + entries[5::24]:  # 16 of them, every skill
        target = np.float32(e["target"])
        ep = oracle.replay(with_goal(params, target, code), e["puck_xy"], e["actions"])
        assert ep.ret == pytest.approx(e["best_return"], rel=1e-5, abs=1e-4), e["name"]
        assert ep.steps == e["steps"] and ep.goal == e["goal"], e["name"]
        skill_goal = ep.goal and float(ep.infos[-1]["first_wall"]) == target[1]
        assert skill_goal == e["skill_goal"], e["name"]
        assert e["best_return"] >= e["teacher_return"] - 1e-3  # never below its skill teacher


@pytest.mark.parametrize("split", ["eval", "validation"])
def test_the_skill_reward_file_is_the_any_path_file_where_the_reward_is_the_same(split):
    """A bank's reward is its own wall's path under both settings, so the two files share every
    bank plan; a direct pair's ruler under the skill's reward is at least the any-path plan
    replayed under that reward (the re-planned straight search kept only where better)."""
    from gdqn_jax.oracle.results import replay_returns

    skill = oracle.read_oracle(Path(oracle.__file__).parent / "data" / f"paper_goals_{split}.json")
    anyp = oracle.read_oracle(Path(oracle.__file__).parent / "data" /
                              f"paper_goals_any_{split}.json")
    pairs = list(zip(skill["layouts"], anyp["layouts"], strict=True))
    for s, a in pairs:
        assert s["name"] == a["name"]
        if s["skill"] != "direct":
            assert s["actions"] == a["actions"] and s["best_return"] == a["best_return"]
    as_skill = replay_returns({**anyp, "settings": {**anyp["settings"], "goal_reward": "skill"}})
    for (s, a), r in zip(pairs, as_skill, strict=True):
        if s["skill"] == "direct":
            assert s["best_return"] >= r - 1e-3, s["name"]
            assert r <= a["best_return"] + 1e-3, s["name"]  # the skill's reward never pays more


# the files of (layout, plan) entries: all of data/ (the task family's episode files, in
# data/tasks/, are replayed by tests/test_task_files.py)
PLANNED_FILES = ALL_SHIPPED


def test_every_random_layout_oracle_file_is_replayed():
    stems = {p.stem for p in PLANNED_FILES}
    assert {"paper_eval", "paper_validation", "paper_goals_eval", "paper_goals_validation",
            "paper_goals_any_eval", "paper_goals_any_validation"} <= stems
    assert all("layouts" in json.loads(p.read_text()) for p in PLANNED_FILES)


@pytest.mark.parametrize("path", PLANNED_FILES, ids=lambda p: p.stem)
def test_every_plan_of_a_shipped_oracle_file_replays_to_its_best_return(path):
    """Each optimality divides by these best returns: every plan of the file, replayed from its
    layout (under its goal, in a goal file) in one vmapped program, scores its best_return (to
    rtol 1e-4: the same float32 sums on another processor may differ in their last bits)."""
    data = oracle.read_oracle(path)
    entries = data["layouts"]
    assert all(len(e["actions"]) == e["steps"] for e in entries), path.stem
    best = np.asarray([e["best_return"] for e in entries])
    np.testing.assert_allclose(oracle.replay_returns(data), best, rtol=1e-4, atol=1e-3,
                               err_msg=path.stem)


def test_a_layout_reseeded_with_a_better_strike_is_planned_from_it(setup):
    """`reseed`: of the small search's layouts, one re-searched (by a tiny search) with the
    shipped, larger search's plan as a fixed candidate scores at least that plan; the others
    stay as they were."""
    res = setup["result"]
    tiny = dict(samples=16, elites=4, profile_iterations=1, iterations=0, polish=2, restarts=1)
    data = {"preset": PRESET, "kind": "grid", "settings": {**tiny, "seed": 0},
            "layouts": [{"name": n, "puck_xy": [float(v) for v in setup["xy"][i]],
                         "best_return": float(res.best_return[i]),
                         "actions": np.asarray(res.actions[i])[:int(res.steps[i])].tolist(),
                         "steps": int(res.steps[i])}
                        for i, n in enumerate(setup["names"])]}
    shipped = oracle.entries(oracle.shipped_oracle(PRESET, "fixed"))["left"]
    assert shipped["best_return"] > data["layouts"][0]["best_return"] + 1.0  # a better strike
    new = oracle.reseed(data, {"left": [("the shipped oracle", shipped["actions"])]})
    left = new["layouts"][0]
    assert left["best_return"] >= shipped["best_return"] - 1e-4
    assert left["reseeded"]["previous_best_return"] == data["layouts"][0]["best_return"]
    assert left["reseeded"]["seeds"][0]["return"] == pytest.approx(shipped["best_return"],
                                                                    rel=1e-5)
    rep = oracle.replay(setup["params"], left["puck_xy"], left["actions"])
    assert rep.ret == pytest.approx(left["best_return"], rel=1e-5) and rep.steps == left["steps"]
    assert new["layouts"][1:] == data["layouts"][1:]
    with pytest.raises(ValueError, match="no layout"):
        oracle.reseed(data, {"nowhere": []})


RULER_FILES = ("fixed", "eval", "validation")


@pytest.mark.parametrize("kind", RULER_FILES)
def test_a_reseeded_entry_is_at_least_every_strike_it_was_seeded_with(kind):
    """Where a policy's strike beat the shipped oracle, the layout was re-searched from it
    (experiments/study.py ruler --write): the entry's best_return is at least the old one and
    every seed's."""
    for e in oracle.shipped_oracle(PRESET, kind)["layouts"]:
        if "reseeded" in e:
            seeded = e["reseeded"]
            assert e["best_return"] >= seeded["previous_best_return"], e["name"]
            assert seeded["seeds"], e["name"]
            for s in seeded["seeds"]:
                assert e["best_return"] >= s["return"] - 1e-4, (e["name"], s["source"])


@pytest.mark.slow
def test_no_aimed_teacher_beats_the_shipped_oracle():
    """The oracle is the ruler: on the paper preset's fixed, evaluation and validation files no
    aimed teacher (goal bonus 100; grid or per-mode search; the default margin or the narrow
    teacher's 0.003, which the narrow-aim controller copies) scores above a best_return."""
    from gdqn_jax.env.rollout import NO_OP, OnState, live_actions, rollout, rollout_plan
    from gdqn_jax.teachers import aimed

    env, params = gdqn_jax.make(preset=PRESET)
    for search in ("grid", "modes"):
        for margin in (aimed.AIM_MARGIN, 0.003):
            act = OnState(lambda s, a=search, m=margin: aimed.aimed_teacher_action(
                s, params, 100.0, search=a, margin=m))

            def one(p, act=act):
                plan = live_actions(rollout(env, params, p, act, record=True), NO_OP)
                return rollout_plan(env, params, p, plan).ret

            run = jax.jit(lambda xs, one=one: jax.lax.map(one, xs, batch_size=16))
            for kind in RULER_FILES:
                xy, best = oracle.layout_arrays(oracle.shipped_oracle(PRESET, kind))
                ratio = np.asarray(run(jnp.asarray(xy))) / best
                assert ratio.max() <= 1.0 + 1e-6, (kind, search, margin, ratio.max())


def test_keep_better_takes_the_other_goal_files_plan_where_it_replays_higher():
    # the any-path file's plans, replayed under the skill's reward, against a skill file whose
    # two direct entries are made to look worse: those two are replaced, each by the other
    # file's plan at its return under the skill's reward; every other entry is kept
    import copy

    from gdqn_jax.oracle.results import keep_better_goal_plans, replay_returns

    data_dir = Path(oracle.__file__).parent / "data"
    skill = oracle.read_oracle(data_dir / "paper_goals_eval.json")
    anyp = oracle.read_oracle(data_dir / "paper_goals_any_eval.json")
    worse = copy.deepcopy(skill)
    picked = [i for i, e in enumerate(worse["layouts"]) if e["skill"] == "direct"][:2]
    for i in picked:
        worse["layouts"][i]["best_return"] = -1e9
    out = keep_better_goal_plans(worse, anyp)
    as_skill = replay_returns({**anyp, "settings": {**anyp["settings"], "goal_reward": "skill"}})
    for i, (e, before) in enumerate(zip(out["layouts"], worse["layouts"], strict=True)):
        if i in picked:
            assert e["actions"] == anyp["layouts"][i]["actions"]
            assert e["best_return"] == pytest.approx(float(as_skill[i]), rel=1e-5, abs=1e-4)
            assert e["kept_from"] == "goals_any_eval"
        else:
            assert e == before
    np.testing.assert_allclose(replay_returns(out)[picked], as_skill[picked], rtol=1e-5)
    # the shipped skill file already holds the better plan of each pair
    assert keep_better_goal_plans(skill, anyp)["layouts"] == skill["layouts"]
    with pytest.raises(ValueError, match="different"):
        keep_better_goal_plans(skill, {**anyp, "layouts": anyp["layouts"][::-1]})


def test_keep_better_is_refused_without_goals_or_for_other_pairs(tmp_path, capsys):
    out = tmp_path / "o.json"
    data_dir = Path(oracle.__file__).parent / "data"
    assert oracle.main(["--layouts", "eval", "--keep-better",
                        str(data_dir / "paper_goals_any_eval.json"), "--out", str(out)]) == 2
    assert "--keep-better is for --goals files" in capsys.readouterr().err
    assert oracle.main(["--layouts", "eval", "--goals", "--num-random", "3", "--keep-better",
                        str(data_dir / "paper_goals_any_eval.json"), "--out", str(out)]) == 2
    assert "not the goal file of these 9 pairs" in capsys.readouterr().err
    assert oracle.main(["--layouts", "eval", "--goals", "--goal-reward", "paper",
                        "--out", str(out)]) == 2
    assert "--goal-reward 'paper'" in capsys.readouterr().err
    assert not out.exists()
