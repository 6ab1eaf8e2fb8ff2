"""The static settings (gdqn_jax/agents/config.py): nested groups, each validating itself; flat
names only at the boundary (--set, JSON, an older config.json); the settings listing; and a
config module that imports no agent or env code."""

from __future__ import annotations

import ast
import dataclasses
import json

import pytest

from gdqn_jax import cli
from gdqn_jax.agents import config as settings
from gdqn_jax.agents.config import (
    GROUPS,
    SETTINGS,
    EvalConfig,
    GuidanceConfig,
    LoopConfig,
    NetworkConfig,
    ReplayConfig,
    TaskConfig,
    TrainConfig,
)


def test_the_config_module_imports_no_agent_or_env_code():
    tree = ast.parse(open(settings.__file__).read())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported <= {"__future__", "dataclasses", "typing"}, imported


def test_the_choices_spelt_here_are_the_implementations_own():
    from gdqn_jax.agents import features, learned_aim, skills
    from gdqn_jax.env import goals
    from gdqn_jax.teachers import aimed

    assert settings.FEATURES == features.FEATURES
    assert settings.GOAL_FEATURES == skills.GOAL_FEATURES
    assert settings.GOAL_REWARDS == goals.GOAL_REWARDS
    assert settings.AIM_SEARCHES == aimed.AIM_SEARCHES
    assert settings.AIM_MARGIN == aimed.AIM_MARGIN
    assert settings.AIM_WIDTH == learned_aim.AIM_HIDDEN[0]
    assert (settings.FIT_PUCKS, settings.FIT_STEPS) == (learned_aim.FIT_PUCKS,
                                                        learned_aim.FIT_STEPS)


@pytest.mark.parametrize("group, named", [
    (TaskConfig(mirror_prob=0.5), "task.mirror_prob"),
    (LoopConfig(total_steps=150, chunk_steps=100), "loop.total_steps"),
    (LoopConfig(target_unit="hours"), "loop.target_unit"),
    (ReplayConfig(batch_size=10, buffer_size=5), "replay.batch_size"),
    (NetworkConfig(hidden=(8, 0)), "network.hidden"),
    (NetworkConfig(aim_width=12), "network.aim_width"),
    (GuidanceConfig(teacher="nobody"), "guidance.teacher"),
    (GuidanceConfig(aim_margin=0.0), "guidance.aim_margin"),
    (EvalConfig(num_validation_layouts=300), "evaluation.num_validation_layouts"),
])
def test_each_group_validates_itself_naming_the_setting(group, named):
    with pytest.raises(ValueError, match=rf"^TrainConfig\.{named} = "):
        group.validate()
    # and as part of the whole config
    where = next(g for g, cls in GROUPS.items() if isinstance(group, cls))
    with pytest.raises(ValueError, match=rf"^TrainConfig\.{named} = "):
        dataclasses.replace(TrainConfig(), **{where: group}).validate()


def test_a_config_round_trips_through_its_json_and_its_flat_names():
    config = TrainConfig.from_settings(num_envs=4, chunk_steps=400, hidden=[8, 8],
                                       imitation=2, goals="uniform", teacher="aimed")
    assert config.loop.num_envs == 4 and config.network.hidden == (8, 8)
    assert config.guidance.imitation == "every" and config.task.goals == "uniform"
    assert TrainConfig.from_json(json.loads(json.dumps(config.to_json()))) == config
    assert TrainConfig.from_settings(config.settings()) == config
    # an older config.json was flat
    assert TrainConfig.from_json(config.settings()) == config


@pytest.mark.parametrize("name", ["tables", "loop.teacher", "nowhere.num_envs"])
def test_an_unknown_setting_or_group_exits_2_naming_it_and_writes_nothing(tmp_path, capsys,
                                                                          name):
    out = tmp_path / "run"
    assert cli.main(["train", "--set", f"{name}=1", "--out", str(out)]) == 2
    assert f"--set {name}: unknown name" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ValueError, match="unknown setting"):
        TrainConfig.from_settings({name: 1})


def test_a_setting_is_given_by_its_group_too(tmp_path):
    args = cli.build_parser().parse_args(["train", "--set", "loop.num_envs=4",
                                          "--set", "chunk_steps=400"])
    assert cli.spec_from_args(args).config.loop.num_envs == 4


def test_the_settings_listing_names_every_setting_once_with_its_group_default_and_meaning(
        capsys):
    from gdqn_jax.agents.gdqn import HPARAM_NAMES
    from gdqn_jax.env.params import FIELD_NAMES

    assert cli.main(["settings"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert sorted(names) == sorted([*SETTINGS, *HPARAM_NAMES, *FIELD_NAMES])
    rows = {r[0]: r for r in cli.settings_rows("gdqn")}
    for name, group in SETTINGS.items():
        assert rows[name][1] == group and rows[name][3], name
    assert rows["num_envs"][2] == "1" and rows["teacher"][2] == "'paper'"
    assert all(rows[name][1] == "hparams" and rows[name][3] for name in HPARAM_NAMES)
    assert rows["discount"][2] == "0.99"
    assert cli.main(["--help-settings"]) == 0
    assert capsys.readouterr().out.splitlines() == lines
