"""A trained striker loaded from a run folder: `gdqn_jax.load_policy` and
`gdqn-jax play`.

tests/data/tiny_gdqn and tiny_ddpg are tiny runs (paper preset, buffer 64, batch 16, learning
from 32 steps, hidden 16-16, 2 evaluation layouts), written by

    gdqn-jax train --num-seeds 2 --total-steps 1000 --set chunk_steps=500 ...      # tiny_gdqn
    gdqn-jax train --algo ddpg --seed 3 --total-steps 500 --set chunk_steps=500 ... # tiny_ddpg

Their metrics.csv holds the run's own evaluation of each seed; at 1000 steps seed 1 strikes from
the middle layout for a goal (527.99 in its evaluation) and seed 0 does not (-75.0), so a policy
loaded for the wrong seed fails the replay checks. The paper preset scales every input by 20
(the table's half-length, and twice the top speed of 10).
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import msgpack
import numpy as np
import pytest
from flax import serialization

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.cli import main
from gdqn_jax.env.strike import sample_layout
from gdqn_jax.policy import play

DATA = Path(__file__).parent / "data"
GDQN = DATA / "tiny_gdqn"
DDPG = DATA / "tiny_ddpg"
SCALE = 20.0
FIXED = gdqn_jax.fixed_layouts("paper")


def _raw_params(folder):
    blob = (folder / runs.CHECKPOINT).read_bytes()
    record = msgpack.unpackb(blob[len(runs.MAGIC):], raw=False)
    state = serialization.msgpack_restore(record["state"])
    return state.get("learner", state)["params"]  # GDQN's sit in its learner, DDPG's on top


def _last_eval(folder, seed):
    return [r for r in runs.read_csv(folder / "metrics.csv") if int(r["seed"]) == seed][-1]


def _mlp(torso, x):
    """The torso by hand in float64: Dense + ReLU, then a linear output layer."""
    n = len(torso)
    for i in range(n):
        layer = torso[f"Dense_{i}"]
        x = x @ np.float64(layer["kernel"]) + np.float64(layer["bias"])
        if i < n - 1:
            x = np.maximum(x, 0.0)
    return x


def _observations(n=64):
    """Observations across the agent's half: the mallet anywhere in it at any velocity, the puck
    at rest in the spawn box (x in [-11.4, -1], y in [-5, 5])."""
    rng = np.random.default_rng(7)
    mallet = rng.uniform([-18.0, -8.0], [-2.0, 8.0], (n, 2))
    vel = rng.uniform(-10.0, 10.0, (n, 2))
    puck = rng.uniform([-11.4, -5.0], [-1.0, 5.0], (n, 2))
    zero = np.zeros(n)
    return np.stack([mallet[:, 0], vel[:, 0], mallet[:, 1], vel[:, 1], puck[:, 0], zero,
                     puck[:, 1], zero], axis=1).astype(np.float32)


def _listing(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_load_policy_restores_the_chosen_seeds_networks_exactly():
    raw = _raw_params(GDQN)
    policies = {s: gdqn_jax.load_policy(GDQN, seed=s) for s in (0, 1)}
    for s, pol in policies.items():
        assert (pol.algo, pol.point, pol.seed, pol.env_steps, pol.continuous) == \
            ("gdqn", 0, s, 1000, False)
        # the run's batch is [(point 0, seed 0), (point 0, seed 1)]: seed s is element s
        for got, want in zip(jax.tree.leaves(pol.params), jax.tree.leaves(raw), strict=True):
            assert got.dtype == jnp.float32
            np.testing.assert_array_equal(np.asarray(got), want[s])
    k0 = policies[0].params["params"]["torso"]["Dense_0"]["kernel"]
    k1 = policies[1].params["params"]["torso"]["Dense_0"]["kernel"]
    assert not np.array_equal(np.asarray(k0), np.asarray(k1))


def test_act_and_q_are_the_q_networks_greedy_action_by_hand():
    pol = gdqn_jax.load_policy(GDQN, seed=1)
    obs = _observations()
    torso = jax.tree.map(np.asarray, pol.params["params"]["torso"])
    q_hand = _mlp(torso, np.float64(obs) / SCALE)
    q = np.asarray(jax.jit(pol.q)(obs))
    assert q.shape == (64, 25)
    np.testing.assert_allclose(q, q_hand, rtol=1e-4, atol=1e-4)
    act = np.asarray(jax.jit(pol.act)(obs))
    assert act.dtype == np.int32 and act.shape == (64,)
    top2 = np.sort(q_hand, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-3  # no near-tie that float32 could flip
    assert clear.sum() >= 56
    np.testing.assert_array_equal(act[clear], np.argmax(q_hand, axis=1)[clear])
    assert len(set(act.tolist())) > 1  # a policy that does something
    # one observation at a time gives the same actions; grid_act is act for a DQN run
    np.testing.assert_array_equal([int(pol.act(o)) for o in obs[:8]], act[:8])
    np.testing.assert_array_equal(np.asarray(pol.grid_act(obs)), act)
    # act_fn / q_fn take the parameters as an argument (for jit over them)
    np.testing.assert_array_equal(np.asarray(jax.jit(pol.act_fn)(pol.params, obs)), act)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_loaded_policy_replays_the_runs_own_evaluation(seed):
    pol = gdqn_jax.load_policy(GDQN, seed=seed)
    row = _last_eval(GDQN, seed)
    assert int(row["env_steps"]) == pol.env_steps
    for name in ("left", "middle", "right"):
        played = play(pol, FIXED[name])
        # the run was written on another CPU: the same episode, its return to float32 rounding
        assert played.ret == pytest.approx(float(row[f"eval_{name}_return"]), rel=1e-6), name
        assert played.steps == float(row[f"eval_{name}_steps"]), name
        assert played.goal == bool(float(row[f"eval_{name}_goal"])), name
        assert played.strike == bool(float(row[f"eval_{name}_strike"])), name
    # the 2 random evaluation layouts, drawn as make_eval_set draws them (eval_seed 2024)
    keys = jax.random.split(jax.random.key(2024), 2)
    layouts = np.asarray(jax.vmap(sample_layout, in_axes=(0, None))(keys, pol.env_params))
    rets = [play(pol, xy).ret for xy in layouts]
    assert np.mean(np.float32(rets)) == pytest.approx(float(row["eval_random_return"]),
                                                      rel=1e-6)


def test_seed_1_strikes_from_the_middle_for_a_goal_seed_0_stands_still():
    one = play(gdqn_jax.load_policy(GDQN, seed=1), FIXED["middle"])
    zero = play(gdqn_jax.load_policy(GDQN, seed=0), FIXED["middle"])
    assert one.goal and one.strike and one.ret == pytest.approx(527.992, abs=1e-3)
    assert not zero.strike and zero.steps == 150 and zero.ret == -75.0


def test_a_ddpg_run_gives_the_continuous_actor():
    pol = gdqn_jax.load_policy(DDPG)  # one seed: no need to name it
    assert (pol.algo, pol.seed, pol.continuous) == ("ddpg", 3, True)
    obs = _observations()
    actor = jax.tree.map(np.asarray, pol.params["actor"]["params"]["torso"])
    critic = jax.tree.map(np.asarray, pol.params["critic"]["params"]["torso"])
    accel_hand = 10.0 * np.tanh(_mlp(actor, np.float64(obs) / SCALE))
    accel = np.asarray(jax.jit(pol.act)(obs))
    assert accel.dtype == np.float32 and accel.shape == (64, 2)
    assert np.all(np.abs(accel) <= 10.0)
    np.testing.assert_allclose(accel, accel_hand, rtol=1e-4, atol=1e-4)
    q_hand = _mlp(critic, np.concatenate([np.float64(obs) / SCALE, accel_hand / 10.0],
                                         axis=1))[:, 0]
    np.testing.assert_allclose(np.asarray(pol.q(obs)), q_hand, rtol=1e-4, atol=1e-4)
    # grid_act: the nearest grid action, levels {-10, -5, 0, 5, 10}, index 5 i_x + i_y
    level = np.clip(np.rint(np.float64(accel) / 5.0), -2, 2).astype(int) + 2
    far_from_a_tie = np.all(np.abs(np.abs(np.float64(accel) % 5.0) - 2.5) > 1e-3, axis=1)
    grid = np.asarray(pol.grid_act(obs))
    np.testing.assert_array_equal(grid[far_from_a_tie], (5 * level[:, 0] + level[:, 1])
                                  [far_from_a_tie])
    row = _last_eval(DDPG, 3)
    for name in ("left", "middle", "right"):
        played = play(pol, FIXED[name])
        assert played.ret == pytest.approx(float(row[f"eval_{name}_return"]), rel=1e-6), name
        assert played.steps == float(row[f"eval_{name}_steps"]), name


def test_load_policy_refuses_what_is_not_a_run_folder(tmp_path):
    with pytest.raises(runs.RunFolderError, match=r"no such folder"):
        gdqn_jax.load_policy(tmp_path / "missing")
    with pytest.raises(runs.RunFolderError,
                       match=r"not a run folder \(no config.json and checkpoint.msgpack, no sweep "
                             r"parts\); a run folder is what `gdqn-jax train --out DIR` writes"):
        gdqn_jax.load_policy(tmp_path)
    shutil.copy(GDQN / "config.json", tmp_path / "config.json")
    with pytest.raises(runs.RunFolderError, match=r"without a checkpoint.msgpack"):
        gdqn_jax.load_policy(tmp_path)


def test_a_seed_or_point_the_run_does_not_hold_is_refused_by_name():
    with pytest.raises(ValueError, match=r"seed 5: not in the run .*tiny_gdqn \(its seeds: "
                                         r"\[0, 1\]\)"):
        gdqn_jax.load_policy(GDQN, seed=5)
    with pytest.raises(ValueError, match=r"point 1: not in the run .*tiny_gdqn \(its points: "
                                         r"\[0\]\)"):
        gdqn_jax.load_policy(GDQN, seed=0, point=1)
    with pytest.raises(ValueError, match=r"seed: the run .*tiny_gdqn has seeds \[0, 1\]; choose "
                                         r"one \(seed=\.\.\.\)"):
        gdqn_jax.load_policy(GDQN)


def test_a_sweep_folder_is_searched_for_the_part_that_trained_the_seed(tmp_path):
    """Two parts that each own one seed of a 2-seed run: the seed's part is the one read."""
    spec = runs.read_json(GDQN / "config.json")
    for i in range(2):
        part = tmp_path / f"part-{i}-of-2"
        part.mkdir()
        runs.write_json(part / "config.json", {**spec, "part_index": i, "part_count": 2})
        state = serialization.msgpack_restore(
            msgpack.unpackb((GDQN / runs.CHECKPOINT).read_bytes()[len(runs.MAGIC):],
                            raw=False)["state"])
        own = jax.tree.map(lambda x, i=i: x[i:i + 1], state["learner"]["params"])
        runs.save_checkpoint(part, {**state, "learner": {**state["learner"], "params": own}},
                             {"env_steps": 1000})
    pol = gdqn_jax.load_policy(tmp_path, seed=1)
    assert pol.folder == tmp_path / "part-1-of-2"
    np.testing.assert_array_equal(
        np.asarray(pol.params["params"]["torso"]["Dense_0"]["kernel"]),
        _raw_params(GDQN)["params"]["torso"]["Dense_0"]["kernel"][1])


def test_cli_play_prints_return_steps_goal_and_writes_the_gif(tmp_path, capsys):
    gif = tmp_path / "strike.gif"
    assert main(["play", str(GDQN), "--seed", "1", "--layout", "middle", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    row = _last_eval(GDQN, 1)
    steps = int(float(row["eval_middle_steps"]))
    assert "point 0, seed 1, checkpoint at env step 1000" in out
    assert (f"layout middle (-5, 0): return 527.9920, steps {steps}, goal yes (strike yes, "
            f"wall no)") in out
    assert gif.read_bytes()[:6] == b"GIF89a"
    # x,y names the same layout
    assert main(["play", str(GDQN), "--seed", "1", "--layout=-5,0"]) == 0
    assert f"layout -5,0 (-5, 0): return 527.9920, steps {steps}, goal yes" in \
        capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--seed", "5"], "seed 5: not in the run"),
    (["--seed", "1", "--point", "2"], "point 2: not in the run"),
    ([], "has seeds [0, 1]; choose one"),
    (["--seed", "1", "--layout", "top"], "--layout 'top': expected left, middle, right or x,y"),
    (["--seed", "1", "--layout", "5,0"], "the puck must lie on the table in the agent's half"),
    (["--seed", "1", "--layout=-17,1"], "touches the mallet at home (-17, 0)"),
    (["--seed", "1", "--gif", "strike.png"], "strike.png': the file name must end in .gif"),
], ids=["seed", "point", "no-seed", "layout-name", "layout-half", "layout-home", "gif-name"])
def test_cli_play_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, message):
    before = _listing(GDQN)
    gif = ["--gif", str(tmp_path / "strike.gif")] if "--gif" not in args else []
    if "--gif" in args:
        args = [str(tmp_path / a) if a.endswith(".png") else a for a in args]
    assert main(["play", str(GDQN), *args, *gif]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gdqn-jax play: error: ") and message in err
    assert list(tmp_path.iterdir()) == []
    assert _listing(GDQN) == before


def test_cli_play_refuses_a_non_run_folder(tmp_path, capsys):
    assert main(["play", str(tmp_path), "--gif", str(tmp_path / "s.gif")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_readme_example_a_loaded_policy_drives_the_gymnasium_env():
    import gymnasium as gym

    policy = gdqn_jax.load_policy(GDQN, seed=1)
    act = jax.jit(policy.grid_act)
    env = gym.make("gdqn_jax/AirHockeyStrike-v0", preset=policy.preset, **policy.env_overrides)
    obs, info = env.reset(seed=0, options={"puck_xy": (-5.0, 0.0)})
    ret, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(int(act(obs)))
        ret, done = ret + reward, terminated or truncated
    assert info["goal"] and ret == pytest.approx(527.992, abs=1e-3)


def test_a_checkpoint_of_an_older_format_loads_with_the_notice():
    folder = DATA / "checkpoint_format1"  # a 1-seed run without a format field
    with pytest.warns(runs.CheckpointMigrated, match=r"checkpoint format 1 migrated in memory"):
        pol = gdqn_jax.load_policy(folder)
    row = _last_eval(folder, 0)
    for name in ("left", "middle"):
        assert play(pol, FIXED[name]).ret == pytest.approx(
            float(row[f"eval_{name}_return"]), rel=1e-6)


@pytest.mark.integration
def test_an_advice_run_loads_and_replays_its_own_evaluation(tmp_path):
    """A run whose network takes features=advice (the aim features and the aimed teacher's
    action one-hot), trained here in a few hundred steps: the loaded policy computes the
    features from the raw observation itself, and its episodes are the run's last evaluation.
    Half the steps learn the teacher's labels (imitation=2, every episode guided; the paper's
    teacher guides, whose line in curves.png compiles in a fraction of the aimed one's), so the
    trained network has left the initial one's play: its last evaluation differs from the
    step-0 row, and not every layout ends alike."""
    out = tmp_path / "run"
    sets = ["features=advice", "teacher=paper", "imitation=2", "eps_p=1", "learning_rate=1e-3",
            "chunk_steps=100", "buffer_size=64", "batch_size=16", "learning_starts=32",
            "hidden=16,16", "num_eval_layouts=2", "max_steps_in_episode=40"]
    assert main(["train", "--total-steps", "200", *[a for s in sets for a in ("--set", s)],
                 "--no-progress", "--no-gif", "--no-plot", "--out", str(out)]) == 0
    assert not (out / "curves.png").exists() and not (out / "strike_left.gif").exists()
    pol = gdqn_jax.load_policy(out)
    assert (pol.algo, pol.seed, pol.env_steps, pol.continuous) == ("gdqn", 0, 200, False)
    assert int(pol.env_params.max_steps_in_episode) == 40
    rows = runs.read_csv(out / "metrics.csv")
    first, row = rows[0], rows[-1]
    assert int(first["env_steps"]) == 0 and int(row["env_steps"]) == 200
    steps = {}
    for name in ("left", "middle", "right"):
        played = play(pol, FIXED[name])
        assert runs.format_value(np.float32(played.ret)) == row[f"eval_{name}_return"], name
        assert played.steps == float(row[f"eval_{name}_steps"]), name
        assert played.goal == bool(float(row[f"eval_{name}_goal"])), name
        assert played.strike == bool(float(row[f"eval_{name}_strike"])), name
        steps[name] = played.steps
    keys = jax.random.split(jax.random.key(2024), 2)
    layouts = np.asarray(jax.vmap(sample_layout, in_axes=(0, None))(keys, pol.env_params))
    rets = [play(pol, xy).ret for xy in layouts]
    assert np.mean(np.float32(rets)) == pytest.approx(float(row["eval_random_return"]),
                                                      rel=1e-6)
    # a replay that tells this network from others: not every layout ends alike, and the
    # initial network's evaluation was another
    assert len(set(steps.values())) > 1 or len(set(rets)) > 1
    assert any(first[f"eval_{n}_steps"] != row[f"eval_{n}_steps"] for n in FIXED)
