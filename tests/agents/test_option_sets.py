"""The shipped option sets (gdqn_jax/configs/*.json): each loads and builds a valid run, and a set
with an unknown section or name is refused, naming it, by the library and by the command line."""

from __future__ import annotations

import json

import pytest

from gdqn_jax import cli
from gdqn_jax.agents import option_sets
from gdqn_jax.agents.common import TrainConfig
from gdqn_jax.agents.gdqn import make_hparams
from gdqn_jax.env.params import make_params


def test_the_six_sets_ship():
    assert option_sets.shipped() == ["advice", "authors", "dagger", "narrow_aim", "paper",
                                     "skills"]


def test_the_narrow_aim_set_is_the_dagger_recipe_with_the_precise_narrow_aim():
    beyond, alone = option_sets.option_set("narrow_aim"), option_sets.option_set("dagger")
    assert beyond["hparams"] == alone["hparams"] and beyond["env"] == alone["env"]
    extra = {k: v for k, v in beyond["config"].items() if k not in alone["config"]}
    assert extra == {"aim_margin": 0.003, "aim_symmetric": 1, "aim_width": 128,
                     "aim_fit_pucks": 65536, "aim_fit_steps": 16000, "policy": "aim_controller"}
    assert {k: beyond["config"][k] for k in alone["config"]} == alone["config"]


def test_the_skills_set_is_the_dagger_recipe_on_goals():
    skills, alone = option_sets.option_set("skills"), option_sets.option_set("dagger")
    assert skills["config"]["goals"] == "uniform"
    assert skills["hparams"] == alone["hparams"]
    same = {k: v for k, v in alone["config"].items()
            if k not in ("aim_search", "num_validation_layouts")}
    assert {k: skills["config"][k] for k in same} == same


def test_the_dagger_set_needs_no_teacher_at_run_time():
    # its input is the observation and a learned aim (features without the search), and it is
    # DAgger throughout: the imitation loss alone, no TD term
    s = option_sets.option_set("dagger")
    assert s["config"]["features"] == "learned_aim" and s["config"]["imitation"] == "every"
    assert s["config"]["loss"] == "imitation" and s["config"]["demo_loss"] == "ce"


@pytest.mark.parametrize("name", option_sets.shipped())
def test_each_shipped_set_loads_and_validates(name):
    raw = json.loads((option_sets.CONFIGS / f"{name}.json").read_text())
    assert isinstance(raw.get("about"), str) and len(raw["about"]) > 40  # says what it is
    s = option_sets.option_set(name)
    cfg = dict(s["config"])
    if "hidden" in cfg:
        cfg["hidden"] = tuple(cfg["hidden"])
    TrainConfig.from_settings(**cfg).validate()
    make_hparams("gdqn", **s["hparams"])
    make_params("paper", **s["env"])
    # and through the command line, as `--hparams NAME` resolves it
    spec = cli.spec_from_args(cli.build_parser().parse_args(["train", "--hparams", name]))
    assert spec.option_set == name
    flat = spec.config.settings()
    assert all(flat[k] == (tuple(v) if isinstance(v, list) else v)
               for k, v in s["config"].items())
    assert spec.points == [{k: float(v) for k, v in s["hparams"].items()}]


@pytest.mark.parametrize("old, new", sorted(option_sets.RENAMED.items()))
def test_an_old_set_name_loads_the_renamed_set_with_a_note(capsys, old, new):
    assert option_sets.option_set(old) == option_sets.option_set(new)
    spec = cli.spec_from_args(cli.build_parser().parse_args(["train", "--hparams", old]))
    assert spec.option_set == new
    assert f"option set {old!r} is now called {new!r}" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["dagger", "advice", "narrow_aim"])
def test_the_about_lines_say_what_the_recipe_learns_from(name):
    about = json.loads((option_sets.CONFIGS / f"{name}.json").read_text())["about"]
    assert "No shipped striker above 0.9 of the oracle learns from reward" in about
    if name == "narrow_aim":
        assert "equals its own teacher" in about and "0.9857" in about and "0.9863" in about


def test_the_authors_set_is_the_authors_settings():
    s = option_sets.option_set("authors")
    assert s["config"] == {"target_unit": "episodes", "learning_starts_episodes": 5}
    assert s["env"] == {"max_steps_in_episode": 300}
    assert (s["hparams"]["discount"], s["hparams"]["ou_sigma"], s["hparams"]["ou_repel"]) == \
        (0.999, 15.0, 1.0)


@pytest.mark.parametrize("data, named", [
    ({"hparams": {}, "configs": {}}, "unknown key 'configs'"),
    ({"config": {"tables": 4}}, "unknown key 'tables' in section 'config'"),
    ({"hparams": {"lr": 1e-3}}, "unknown key 'lr' in section 'hparams'"),
    ({"env": {"gravity": 9.8}}, "unknown key 'gravity' in section 'env'"),
    ({"config": {"total_steps": 10}}, "unknown key 'total_steps' in section 'config'"),
    ({"config": [1]}, "section 'config' must be an object"),
    ([1, 2], "an option set is a JSON object"),
])
def test_a_set_with_an_unknown_key_is_refused_naming_it(tmp_path, capsys, data, named):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=named):
        option_sets.option_set(str(path))
    out = tmp_path / "run"
    assert cli.main(["train", "--hparams", str(path), "--out", str(out)]) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()  # nothing written


def test_legacy_imitation_numbers_name_the_same_mode():
    assert [TrainConfig.from_settings(imitation=v).guidance.imitation
            for v in (0, 1, 2, False, True, "2")] == \
        ["off", "guided", "every", "off", "guided", "every"]


def test_the_config_is_its_groups_and_each_flat_name_has_one_home():
    import dataclasses as dc

    from gdqn_jax.agents.config import GROUPS, SETTINGS, TOP, ReplayConfig

    assert TrainConfig.from_settings(n_step=3).replay == ReplayConfig(n_step=3)
    assert TrainConfig.from_settings({"replay.n_step": 3}) == \
        TrainConfig.from_settings(n_step=3)
    grouped = [f.name for cls in GROUPS.values() for f in dc.fields(cls)]
    assert len(grouped) == len(set(grouped)) == len(SETTINGS)
    assert [f.name for f in dc.fields(TrainConfig)] == [*TOP, *GROUPS]
    with pytest.raises(ValueError, match="loop.n_step: unknown setting"):
        TrainConfig.from_settings({"loop.n_step": 3})
    with pytest.raises(ValueError, match="tables: unknown setting"):
        TrainConfig.from_settings(tables=3)
