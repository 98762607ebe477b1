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


# --- progress within an evaluation cell ------------------------------------------------------------
class Stream:
    def __init__(self) -> None:
        self.text = ""

    def write(self, text: str) -> None:
        self.text += text

    def flush(self) -> None:
        pass


def test_cell_progress_rewrites_one_line_on_a_terminal_and_logs_lines_otherwise(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(cli.time, "time", lambda: clock[0])
    live = cli.CellProgress(every=30.0, live=True, stream=Stream())
    live.start(1, 2)
    clock[0] += 1.0
    live(3, 10)
    live(4, 10)  # within a quarter of a second: not redrawn
    clock[0] += 1.0
    live(10, 10)  # the cell's row follows: no line
    assert live.stream.text == "\r  cell 1/2: 3/10 trials, 1s"
    live.clear()
    assert live.stream.text.endswith("\r" + " " * len("  cell 1/2: 3/10 trials, 1s") + "\r")
    log = cli.CellProgress(every=30.0, live=False, stream=Stream())
    log.start(2, 2)
    clock[0] += 10.0
    log(1, 10)  # 10 s: not yet
    clock[0] += 25.0
    log(2, 10)
    assert log.stream.text == "  cell 2/2: 2/10 trials, 35s\n"
    quiet = cli.CellProgress(every=None, live=False, stream=Stream())
    clock[0] += 100.0
    quiet(5, 10)
    assert quiet.stream.text == ""


def gbsrl(*args: str, cwd: Path = ROOT):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "gbsrl_sb3", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_evaluate_into_a_folder_of_its_own_that_table_reads_with_progress_in_a_log(tmp_path):
    """README's route: a shipped model evaluated with -o DIR/eval.csv; `gbsrl table DIR` reads DIR as a run dir."""
    mine = tmp_path / "my_results" / "ours"
    res = gbsrl("evaluate", str(OURS), "--episodes", "3", "--arrival", "1.0", "--log-every", "0", "-o",
                str(mine / "eval.csv"))
    assert res.returncode == 0, res.stderr
    assert "  cell 1/1: 1/3 trials" in res.stderr and "  cell 1/1: 2/3 trials" in res.stderr  # stderr is a log here
    assert "trials" not in res.stdout.split("\n", 1)[1]  # the table on stdout stays clean
    assert (mine / "config.yml").read_bytes() == (OURS / "config.yml").read_bytes()
    mappo = ROOT / "results" / "runs" / "mappo" / "seed0"
    res = gbsrl("table", str(mine), str(mappo), "-o", str(tmp_path / "tables"))
    assert res.returncode == 0, res.stderr
    from gbsrl_sb3.store.rundir import read_csv

    assert {r["config"] for r in read_csv(tmp_path / "tables" / "table1.csv")} == {"ours", "mappo"}
    res = gbsrl("evaluate", str(mappo), "--episodes", "1", "-o", str(mine / "eval.csv"))  # another run, same folder
    assert res.returncode != 0 and "is another run's (or the same run's with another screen); one folder" in res.stderr
    assert res.stdout == ""  # refused before anything ran
    res = gbsrl("evaluate", str(OURS), "--episodes", "1", "--arrival", "1.0", "--no-progress", "-o",
                str(tmp_path / "loose.csv"))  # a file `gbsrl table` does not read: no config beside it
    assert res.returncode == 0 and not (tmp_path / "config.yml").exists(), res.stderr


def test_a_folder_evaluated_with_another_screen_holds_that_screens_config(tmp_path):
    """-o DIR/eval.csv with --screen-set: the config beside it is the run's with the screen evaluated, so
    `gbsrl table` never shows the overridden screen's figures under the trained screen, and will not
    average that folder with the run's own evaluation as if it were another seed of it."""
    import yaml

    mine = tmp_path / "open" / "seed0"
    res = gbsrl("evaluate", str(OURS), "--episodes", "1", "--arrival", "1.0", "--no-progress", "--screen-set",
                "escape_side=open", "-o", str(mine / "eval.csv"))
    assert res.returncode == 0, res.stderr
    trained, beside = (yaml.safe_load((d / "config.yml").read_text()) for d in (OURS, mine))
    assert beside["screen"] == {**trained["screen"], "escape_side": "open"}
    assert {k: v for k, v in beside.items() if k != "screen"} == {k: v for k, v in trained.items() if k != "screen"}
    assert "with the screen evaluated (escape_side=open)" in res.stdout
    res = gbsrl("evaluate", str(OURS), "--episodes", "1", "--arrival", "1.0", "--no-progress", "-o",
                str(mine / "eval.csv"))  # the run's own screen into the folder of another screen: refused
    assert res.returncode != 0 and "or the same run's with another screen" in res.stderr
    own = tmp_path / "own" / "seed0"
    assert gbsrl("evaluate", str(OURS), "--episodes", "1", "--arrival", "1.0", "--no-progress", "-o",
                 str(own / "eval.csv")).returncode == 0
    res = gbsrl("table", str(mine), str(own), "-o", str(tmp_path / "tables"))
    assert res.returncode != 0 and "are not seeds of one configuration: screen.escape_side" in res.stderr, res.stderr


def test_checkpoint_best_is_the_runs_best_model(tmp_path):
    (tmp_path / "best_model.zip").write_bytes(b"")
    assert cli.checkpoint_arg(tmp_path, "best") == str(tmp_path / "best_model.zip")
    assert cli.checkpoint_arg(tmp_path, "400000") == "400000" and cli.checkpoint_arg(tmp_path, None) is None
    with pytest.raises(FileNotFoundError, match=r"--checkpoint best: .*best_model\.zip does not exist; .*--eval-freq"):
        cli.checkpoint_arg(tmp_path / "other", "best")


# --- a sweep says what it does -------------------------------------------------------------------------
def test_a_sweep_prints_each_task_as_it_starts_and_ends_and_a_status_line(tmp_path, capsys):
    sets = ["n_worlds=1", "hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1",
            "env.t_max=30", "checkpoint_freq=64"]
    cli.main(["sweep", "mappo", "--seeds", "0", "--runs-root", str(tmp_path / "runs"), "--timesteps", "640",
              "--no-evaluate", "--num-cpus", "1", "--status-every", "0.5", *[a for s in sets for a in ("--set", s)]])
    out = capsys.readouterr().out
    lines = out.splitlines()
    started = [k for k, line in enumerate(lines) if line.startswith("started mappo+") and " seed 0 on " in line]
    ended = [k for k, line in enumerate(lines) if line.startswith("[1/1] mappo+") and ": trained" in line]
    assert len(started) == 1 and len(ended) == 1 and started[0] < ended[0], out
    assert "agent-steps/s while learning" in lines[ended[0]]
    status = [line for line in lines if line.startswith("sweep ") and " done" in line]
    assert any("0/1 done; running mappo+" in line and line.endswith("; 0 waiting") for line in status), out
    from gbsrl_sb3.run.sweep import read_summary

    (row,) = read_summary(tmp_path / "runs" / "tables" / "sweep.csv")
    assert float(row["learn_steps_per_s"]) > 0 and "steps_per_s" not in row
    old = tmp_path / "old.csv"  # a sweep.csv written before the column's rename
    old.write_text("config,name,seed,status,steps_per_s\nzoo/ours.yml,ours,0,trained,812.5\n")
    assert read_summary(old)[0]["learn_steps_per_s"] == "812.5"


def test_evaluate_threads_change_no_trial_and_a_bad_count_is_named(tmp_path):
    """--threads limits torch's threads (a second core stays free for a training); the trials are the same."""
    for k in (1, 2):
        res = gbsrl("evaluate", str(OURS), "--episodes", "2", "--arrival", "1.0", "--threads", str(k), "--no-progress",
                    "-o", str(tmp_path / f"t{k}.csv"))
        assert res.returncode == 0, res.stderr
    for name in ("t{}.csv", "t{}_episodes.csv"):
        assert (tmp_path / name.format(1)).read_bytes() == (tmp_path / name.format(2)).read_bytes()
    with pytest.raises(SystemExit, match="gbsrl evaluate: --threads must be >= 1, got 0"):
        cli.main(["evaluate", str(OURS), "--threads", "0"])


def test_the_lists_the_parser_spells_out_are_the_librarys() -> None:
    """The parser names some choices itself (importing the env and the runs would slow every
    ``gbsrl --help``): they must be the values the library accepts."""
    from envs.scenario import GUIDES
    from gbsrl_sb3.run.scale import RULES

    evaluate = cli.build_parser()._subparsers._group_actions[0].choices["evaluate"]
    choices = {a.dest: tuple(a.choices or ()) for a in evaluate._actions}
    assert choices["guide"] == GUIDES and choices["zero_shot_rule"] == RULES
