"""What the learner learns from its teacher (guidance.loss, guidance.imitation, demo_loss): the
imitation loss by hand, alone (a DAgger copy, no TD term) or with the TD loss, and through the
trainer; and the retired ways to lean on the teacher less, refused by name."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import cli, runs
from gdqn_jax.agents import replay
from gdqn_jax.agents.config import RETIRED
from gdqn_jax.agents.gdqn import (
    TrainConfig,
    loss_fn,
    make_components,
    make_hparams,
    make_train,
)
from gdqn_jax.env import StrikeEnv, make_params

ENV, PARAMS = StrikeEnv(), make_params("paper")
CFG = TrainConfig.from_settings(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8,
                                hidden=(8,), learning_starts=40, num_eval_layouts=2,
                                imitation="every")


def _fake_q(params, obs):
    """A 'network' whose Q-values are a table indexed by the row's first input."""
    return params["q"][obs[..., 0].astype(jnp.int32)]


ONLINE = {"q": jnp.asarray([[9.0, 0.0, 1.0], [9.0, 0.0, 1.0], [0.0, 9.0, 1.0]])}
OBS = jnp.asarray([[0.0], [1.0], [2.0]])
BATCH = replay.Transition(obs=OBS, action=jnp.asarray([0, 0, 1]),
                          reward=jnp.asarray([100.0, -50.0, 7.0]), next_obs=OBS,
                          terminated=jnp.asarray([True, True, True]),
                          teacher=jnp.asarray([2, 2, 1]))


def _loss(loss, **sets):
    c = make_components(CFG.with_settings(loss=loss, **sets), ENV, PARAMS)
    hp = make_hparams("gdqn", demo_margin=0.5, demo_weight=2.0)
    return float(loss_fn(c._replace(q_stored=_fake_q), ONLINE, ONLINE, BATCH, 0.99, hp))


def test_each_loss_by_hand():
    # margins: rows 0 and 1 max(9.5, 0.5, 1) - 1 = 8.5; row 2 (label 1, greedy 1) 0; weight 2
    imitation = 2.0 * 17.0 / 3.0
    # TD errors at terminals: r - Q(s, a) = 100 - 9, -50 - 9, 7 - 9
    td = np.mean(0.5 * np.asarray([91.0, -59.0, -2.0]) ** 2)
    np.testing.assert_allclose(_loss("imitation"), imitation, rtol=1e-6)
    np.testing.assert_allclose(_loss("td+imitation"), td + imitation, rtol=1e-6)
    np.testing.assert_allclose(_loss("td", imitation="off"), td, rtol=1e-6)


def test_the_cross_entropy_imitation_loss_by_hand():
    """demo_loss=ce: -log softmax(Q)[label] on each labelled row, weighted as the margin is."""
    c = make_components(CFG.with_settings(demo_loss="ce", loss="imitation"), ENV, PARAMS)
    c = c._replace(q_stored=_fake_q)
    online = {"q": jnp.asarray([[0.0, 0.0, np.log(2.0)], [0.0, 0.0, 0.0], [0.0, 9.0, 1.0]])}
    obs = jnp.asarray([[0.0], [1.0]])
    batch = replay.Transition(obs=obs, action=jnp.asarray([0, 0]), reward=jnp.zeros(2),
                              next_obs=obs, terminated=jnp.asarray([True, True]),
                              teacher=jnp.asarray([2, 1]))
    hp = make_hparams("gdqn", demo_weight=3.0)
    got = loss_fn(c, online, online, batch, 0.99, hp)
    # row 0: softmax of (0, 0, log 2) gives the label 2 / 4; row 1: 1 / 3; mean, weight 3
    np.testing.assert_allclose(got, 3.0 * (np.log(2.0) + np.log(3.0)) / 2, rtol=1e-6)


def test_an_imitation_only_program_computes_no_td_term():
    """loss=imitation is its own program, with no traced cond: its gradient step never reads
    the next observation (the TD target's input); td+imitation's does."""
    hp = make_hparams("gdqn", demo_margin=0.5)

    def next_obs_grad(loss):
        c = make_components(CFG.with_settings(loss=loss), ENV, PARAMS)._replace(q_stored=_fake_q)
        def f(online):
            return loss_fn(c, online, online, BATCH.replace(next_obs=OBS + 1.0), 0.99, hp)
        jaxpr = str(jax.make_jaxpr(f)(ONLINE))
        # the table row the next observation picks (rows 1 and 2) takes gradient only via TD
        return jaxpr, np.asarray(jax.grad(f)(ONLINE)["q"])

    jaxpr, grad = next_obs_grad("imitation")
    assert "cond" not in jaxpr
    _, grad_td = next_obs_grad("td+imitation")
    assert not np.array_equal(grad, grad_td)


def test_the_loss_changes_the_trainers_updates():
    hp = make_hparams("gdqn", eps_p=0.5)
    params = {}
    for loss in ("imitation", "td+imitation"):
        trainer = make_train(CFG.with_settings(loss=loss), ENV, PARAMS)
        ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(2), hp), hp)
        assert np.isfinite(float(m.loss)) and int(ts.updates) > 0
        params[loss] = jax.tree.leaves(ts.params)
    assert any(not np.array_equal(a, b) for a, b in zip(*params.values(), strict=True))


@pytest.mark.parametrize("sets, named", [
    (["imitation=always"], "TrainConfig.guidance.imitation"),
    (["imitation=every", "demo_loss=hinge"], "TrainConfig.guidance.demo_loss"),
    (["teacher=aimed", "aim_search=fine"], "TrainConfig.guidance.aim_search"),
    (["loss=imitation"], "TrainConfig.guidance.loss"),  # no labelled rows
    (["imitation=every", "loss=td"], "TrainConfig.guidance.loss"),
    (["imitation=every", "loss=dagger"], "TrainConfig.guidance.loss"),
])
def test_a_bad_guidance_setting_exits_2_naming_it(tmp_path, capsys, sets, named):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out)] + [x for s in sets for x in ("--set", s)]
    assert cli.main(argv) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()


def test_imitation_given_alone_learns_both_losses_as_it_always_did():
    assert TrainConfig.from_settings(imitation="every").guidance.loss == "td+imitation"
    assert TrainConfig.from_settings(imitation=1).guidance.loss == "td+imitation"
    assert TrainConfig.from_settings(imitation="off").guidance.loss == "td"


@pytest.mark.parametrize("name, value", [
    ("q_filter", "1"), ("jump_start", "1"), ("jump_horizon", "30"), ("demo_fade_steps", "1000"),
    ("distill_steps", "1000"), ("aim_refine", "1"), ("layer_norm", "1"), ("huber_delta", "10"),
    ("explore_spread", "1"), ("her_prob", "0.5"),
])
def test_a_retired_option_exits_2_saying_where_its_figures_are(tmp_path, capsys, name, value):
    out = tmp_path / "run"
    assert cli.main(["train", "--set", "imitation=every", "--set", f"{name}={value}",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{name}: retired" in err and RETIRED[name] in err
    assert "commit" in RETIRED[name]
    assert not out.exists()
    # and in an option set's JSON
    path = tmp_path / "mine.json"
    section = "config" if name in ("q_filter", "jump_start", "aim_refine", "layer_norm",
                                   "huber_delta", "her_prob") else "hparams"
    path.write_text(json.dumps({section: {name: float(value)}}))
    assert cli.main(["train", "--hparams", str(path), "--out", str(out)]) == 2
    assert "retired" in capsys.readouterr().err
    assert not out.exists()


def test_the_old_spelling_of_no_td_term_is_loss_imitation(capsys):
    args = cli.build_parser().parse_args(["train", "--set", "imitation=every",
                                          "--set", "distill_steps=1000000000"])
    spec = cli.spec_from_args(args)
    assert spec.config.guidance.loss == "imitation" and spec.points == [{}]
    assert "loss='imitation'" in capsys.readouterr().err


def test_an_older_config_json_loads_with_retired_options_at_their_off_value(tmp_path):
    config = CFG.settings()
    old = {**config, "hidden": list(config["hidden"]), "q_filter": False, "jump_start": False,
           "layer_norm": False, "huber_delta": 0.0, "aim_refine": False, "her_prob": 0.0}
    del old["loss"]
    spec = {"config": old, "points": [{"distill_steps": 1e9, "demo_fade_steps": 0}],
            "seeds": [0]}
    loaded = runs.RunSpec.from_json(spec)
    assert loaded.config == CFG.with_settings(loss="imitation")
    assert loaded.points == [{"demo_fade_steps": 0}] or loaded.points == [{}]
    with pytest.raises(runs.RunFolderError, match="q_filter: retired"):
        runs.RunSpec.from_json({**spec, "config": {**old, "q_filter": True}})


def test_an_experiment_file_refuses_a_distillation_phase_that_ends_inside_the_run():
    from gdqn_jax.reproduce import parse_experiment

    bad = {"title": "t", "config": {"imitation": "every", "total_steps": 200,
                                    "chunk_steps": 100},
           "runs": [{"algo": "gdqn", "points": [{"distill_steps": 100}]}]}
    with pytest.raises(ValueError, match="distill_steps: retired"):
        parse_experiment(bad, "bad")
    whole = {**bad, "runs": [{"algo": "gdqn", "points": [{"distill_steps": 200}]}]}
    run = parse_experiment(whole, "ok").runs[0].spec()
    assert run.config.guidance.loss == "imitation" and run.points == [{}]


def test_an_imitation_only_run_logs_its_outputs_as_logits():
    from types import SimpleNamespace

    from gdqn_jax.runner import metric_columns, metric_rows

    dagger = CFG.with_settings(loss="imitation")
    assert "mean_logit" in metric_columns(dagger) and "mean_q" not in metric_columns(dagger)
    assert "mean_q" in metric_columns(CFG) and "mean_logit" not in metric_columns(CFG)
    ts = SimpleNamespace(env_steps=np.array([10]), episodes=np.array([1]), updates=np.array([2]))
    for config, name in ((dagger, "mean_logit"), (CFG, "mean_q")):
        spec = runs.RunSpec(config, [{}], [0])
        (row,) = metric_rows(spec, ts, None, {"mean_q": np.array([3.5])})
        assert row[name] == 3.5 and set(row) & {"mean_q", "mean_logit"} == {name}
