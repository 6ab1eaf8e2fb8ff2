"""The task family on the command line: --task and the --set spellings of its ranges; bad
input exits 2 naming the setting, and writes nothing."""

from __future__ import annotations

import pytest

from gdqn_jax.cli import main

TINY = ["--set", "chunk_steps=100", "--set", "buffer_size=64", "--set", "batch_size=16",
        "--set", "learning_starts=32",
        "--set", "hidden=16,16", "--no-progress", "--no-gif", "--no-plot"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--task", "moving", "--set", "puck_speed_lo=4"],
         "EnvParams.puck_speed_lo = 4.0: must not exceed puck_speed_hi"),
        (["--set", "gain_lo=1.3", "--set", "gain_hi=1.2"],
         "EnvParams.gain_lo = 1.3: must not exceed gain_hi"),
        (["--set", "delay_lo=-1"],
         "EnvParams.delay_lo = -1.0: a command delay is a non-negative step count"),
        (["--set", "delay_lo=2", "--set", "delay_hi=1"],
         "EnvParams.delay_lo = 2.0: must not exceed delay_hi"),
        (["--set", "pos_noise_lo=-0.1"], "EnvParams.pos_noise_lo = -0.1: must be non-negative"),
        (["--task", "randomized", "--set", "vel_noise_lo=-1"],
         "EnvParams.vel_noise_lo = -1.0: must be non-negative"),
    ],
)
def test_bad_ranges_exit_2_naming_the_setting_and_write_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    assert main(["train", "--total-steps", "100", "--out", str(out), *TINY, *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_task_exits_2_naming_it(tmp_path, capsys):
    out = tmp_path / "bad"
    with pytest.raises(SystemExit) as exc:
        main(["train", "--task", "spinning", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--task" in err and "'spinning'" in err and "moving" in err
    assert not out.exists()
