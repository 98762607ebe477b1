"""The gbsrl command as users of RL Zoo and SB3 expect it: zoo names, one output flag, no silent
abbreviations, the subcommand's own usage on a bad argument, errors before any output."""

from __future__ import annotations

from pathlib import Path

import pytest

from gbsrl_sb3 import __version__, cli

ROOT = Path(__file__).resolve().parents[1]
OURS = ROOT / "results" / "runs" / "ours" / "seed0"


def test_a_zoo_name_is_its_file_and_a_wrong_one_lists_the_zoo(tmp_path):
    assert cli.zoo_config("ours") == cli.ZOO / "ours.yml"
    assert cli.zoo_config("zoo/ours.yml") == Path("zoo/ours.yml")  # a path stays a path
    with pytest.raises(FileNotFoundError, match=r"nope: neither a config file nor a zoo config \(gbsrl list: .*mappo"):
        cli.zoo_config("nope")


def test_abbreviations_are_refused_with_the_subcommands_usage(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["evaluate", str(OURS), "--episode", "5"])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert "gbsrl evaluate: error: unrecognized arguments: --episode 5" in err
    assert err.startswith("usage: gbsrl evaluate")  # not the top level's usage


def test_one_output_flag_with_the_old_names_kept():
    parser = cli.build_parser()
    for flag in ("-o", "--output", "--out"):
        argv = ["evaluate", "r", flag, "x.csv"]
        assert parser.parse_args(argv).out == "x.csv"
    for argv in (["tune", "ours", "-o", "d"], ["tune", "ours", "--out-dir", "d"]):
        assert parser.parse_args(argv).out_dir == "d"


def test_evaluate_on_a_missing_run_dir_prints_nothing_but_the_error(capsys, tmp_path):
    with pytest.raises(SystemExit, match=r"gbsrl evaluate: .*nope: no such run dir"):
        cli.main(["evaluate", str(tmp_path / "nope")])
    assert capsys.readouterr().out == ""


def test_version(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert capsys.readouterr().out.strip() == f"gbsrl-sb3 {__version__}"


def test_render_takes_the_run_dir_as_evaluate_does_and_plays_the_scenario_asked(tmp_path, monkeypatch):
    import envs.rendering

    seen = {}

    def fake_gif(env, path, **kwargs):
        seen["layout"], seen["caption"] = env.config.layout, kwargs["caption"]
        return {"outcome": "cut short"}

    monkeypatch.setattr(envs.rendering, "episode_gif", fake_gif)
    cli.main(["render", str(OURS), "--scenario", "corridor", "--max-steps", "2", "-o", str(tmp_path / "a.gif")])
    assert seen["layout"] == "corridor" and "on corridor" in seen["caption"]
    cli.main(["render", "--run-dir", str(OURS), "--max-steps", "2", "-o", str(tmp_path / "b.gif")])
    assert seen["layout"] != "corridor"  # the run's own scenario


def test_tensorboard_log_is_a_flag_that_changes_neither_the_name_nor_the_seed_group(tmp_path):
    from gbsrl_sb3.store.runconfig import check_seed_group

    res = __import__("subprocess").run(
        [__import__("sys").executable, "-m", "gbsrl_sb3", "train", "mappo", "--tensorboard-log", str(tmp_path / "tb"),
         "--timesteps", "64", "--set", "n_worlds=1", "--set", "hyperparams.n_steps=16", "--set", "hyperparams.batch_size=64",
         "--set", "hyperparams.n_epochs=1", "--run-dir", str(tmp_path / "run"), "--no-progress"],
        capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert any((tmp_path / "tb").rglob("events.out.tfevents.*"))
    import yaml

    cfg = yaml.safe_load((tmp_path / "run" / "config.yml").read_text())
    assert cfg["name"].startswith("mappo+") and "tensorboard" not in cfg["name"]
    other = {**cfg, "seed": 1, "hyperparams": {k: v for k, v in cfg["hyperparams"].items() if k != "tensorboard_log"}}
    check_seed_group([(tmp_path / "run", cfg), (tmp_path / "other", other)])  # seeds of one configuration
