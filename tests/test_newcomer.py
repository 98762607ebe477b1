"""A newcomer's first hour: a readable training log, TensorBoard, evaluate's progress and
checkpoints, `gbsrl list`, help with defaults, run names from overrides, no silent merging of
runs, gymnasium registration."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

from gbsrl_sb3 import cli
from gbsrl_sb3.report.tables import build_tables
from gbsrl_sb3.run.config import load_config, override_name
from gbsrl_sb3.run.progress import TrainingLog, episode_rates
from gbsrl_sb3.run.train import train
from gbsrl_sb3.store.diff import config_differences
from gbsrl_sb3.store.models import checkpoints
from gbsrl_sb3.store.runconfig import SEED_INDEPENDENT_KEYS, check_seed_group
from gbsrl_sb3.store.rundir import EVAL_FILE, write_csv

ROOT = Path(__file__).resolve().parents[1]
MAPPO = ROOT / "zoo" / "mappo.yml"
TINY = ["n_worlds=1", "hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1",
        "checkpoint_freq=128", "env.t_max=30", "policy_kwargs.d_model=16"]


def gbsrl(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gbsrl_sb3", *args], cwd=cwd, capture_output=True, text=True, timeout=300)


# --- the training log ----------------------------------------------------------------------------
def test_episode_rates_over_the_window():
    eps = [{"r": r, "outcome": o, "intervention_rate": i} for r, o, i in
           [(1.0, "collision", math.nan), (2.0, "success", 0.1), (4.0, "success", 0.3), (6.0, "timeout", math.nan)]]
    rates = episode_rates(eps, window=3)
    assert rates["return"] == 4.0 and rates["success"] == pytest.approx(2 / 3) and rates["timeout"] == pytest.approx(1 / 3)
    assert rates["collision"] == 0.0 and rates["intervention"] == pytest.approx(0.2)
    assert all(math.isnan(v) for v in episode_rates([], 10).values())


def test_training_prints_log_lines_and_logs_the_rates(tmp_path):
    lines = []
    cfg = load_config(MAPPO, [*TINY, "n_timesteps=512"])
    import gbsrl_sb3.run.train as train_module

    original = train_module.TrainingLog

    def capturing(*args, **kwargs):
        return original(*args, **{**kwargs, "echo": lines.append})

    train_module.TrainingLog = capturing
    try:
        train(cfg, tmp_path / "run", progress_bar=False, log_every=0)
    finally:
        train_module.TrainingLog = original
    assert len(lines) >= 2  # every rollout (log_every=0), and once at the end
    assert lines[-1].startswith("mappo  512/512 agent-steps (100%)") and "/s" in lines[-1]
    assert any("success" in line and "collision" in line and "timeout" in line for line in lines)
    header = (tmp_path / "run" / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"rollout/success_rate", "rollout/collision_rate", "rollout/timeout_rate"} <= set(header)


def test_log_line_reads_like_the_docstring():
    class FakeMonitor:
        episodes = [{"r": -12.34, "outcome": "success", "intervention_rate": 0.041}]

    log = TrainingLog(FakeMonitor(), "ours", 2_000_000, echo=print)
    log._t0 = log._last_print = 0.0
    line = log.line(episode_rates(FakeMonitor.episodes, 100))
    assert line.startswith("ours  0/2.00M agent-steps (0%)")
    assert "return -12.3  success 100%  collision 0%  timeout 0%  screen 4.1%" in line


def test_cli_log_goes_to_a_redirected_stdout(tmp_path):
    args = [a for s in [*TINY, "n_timesteps=256"] for a in ("--set", s)]
    res = gbsrl("train", str(MAPPO), "--run-dir", str(tmp_path / "run"), "--log-every", "0", *args)
    assert res.returncode == 0, res.stderr
    assert "agent-steps" in res.stdout and "256/256" in res.stdout  # no terminal: lines, no bar


def test_tensorboard_gets_the_rates(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = load_config(MAPPO, [*TINY, "n_timesteps=512", f"hyperparams.tensorboard_log={tmp_path / 'tb'}"])
    train(cfg, tmp_path / "run", progress_bar=False, log_every=None)
    events = sorted((tmp_path / "tb" / "mappo_seed0").glob("events.out.tfevents.*"))
    assert events
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/value_loss"} <= tags
    assert {"rollout/success_rate", "rollout/collision_rate"} <= tags


# --- evaluate, list, help --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("newcomer") / "run"
    train(load_config(MAPPO, [*TINY, "n_timesteps=384"]), run, progress_bar=False, log_every=None)
    return run


def test_evaluate_a_checkpoint_shows_progress_and_keeps_the_final_eval(small_run, capsys):
    cli.main(["evaluate", str(small_run), "--episodes", "2", "--arrival", "1.0", "0.3", "--checkpoint", "128"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("2 cell(s) of 2 trials") and len(out) == 4  # header line, column line, one per cell
    assert (small_run / "eval_model_128.csv").is_file() and not (small_run / EVAL_FILE).exists()
    with pytest.raises(SystemExit, match=r"--checkpoint 999: .* \(checkpoints at: 128, 256"):
        cli.main(["evaluate", str(small_run), "--checkpoint", "999"])
    assert [t for t, _ in checkpoints(small_run)][:2] == [128, 256]


def test_list_shows_the_zoo_and_help_shows_defaults():
    res = gbsrl("list")
    assert res.returncode == 0 and "zoo/ours.yml" in res.stdout and "MAPPO baseline" in res.stdout
    assert len(res.stdout.splitlines()) == len(list((ROOT / "zoo").glob("*.yml")))
    helps = gbsrl("evaluate", "--help").stdout
    assert "(default: 100)" in helps and "run dir written by `gbsrl train`" in helps
    assert "gbsrl list" in gbsrl("--help").stdout


# --- names and groups ------------------------------------------------------------------------------
def test_overrides_name_the_run():
    assert override_name("ours", ["env.n_agents=6", "seed=3", "n_timesteps=10"]) == "ours+env.n_agents=6"
    assert override_name("ours", ["policy_kwargs.net_arch=[32, 32]"]) == "ours+policy_kwargs.net_arch=_32,_32"
    assert override_name("ours", ["env.n_agents=6", "name=mine"]) == "mine"
    assert override_name("ours", ["checkpoint_freq=5", "device=cpu"]) == "ours"


def test_cli_train_with_overrides_gets_its_own_name(tmp_path):
    args = [a for s in [*TINY, "n_timesteps=128", "env.n_agents=4"] for a in ("--set", s)]
    res = gbsrl("train", str(MAPPO), "--log-every", "-1", *args, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    name = "mappo+n_worlds=1+hyperparams.n_steps=16+hyperparams.batch_size=64+hyperparams.n_epochs=1+env.t_max=30" \
           "+policy_kwargs.d_model=16+env.n_agents=4"
    assert yaml.safe_load((tmp_path / "runs" / name / "seed0" / "config.yml").read_text())["name"] == name


def test_config_differences_ignore_the_seed_only():
    a = {"name": "x", "seed": 0, "env": {"n_agents": 4, "scenario": "random"}, "n_timesteps": 10, "device": "cpu"}
    b = {"name": "x", "seed": 1, "env": {"n_agents": 6, "scenario": "random"}, "n_timesteps": 20, "device": "cuda"}
    assert config_differences(a, b, allow=SEED_INDEPENDENT_KEYS) == ["env.n_agents", "n_timesteps"]
    assert config_differences(a, {**a, "seed": 5}, allow=SEED_INDEPENDENT_KEYS) == []
    assert config_differences(a, b) == ["device", "env.n_agents", "n_timesteps", "seed"]
    assert config_differences(a, b, allow=("env",)) == ["device", "n_timesteps", "seed"]


def _fake_evaluated_run(path: Path, seed: int, n_agents: int) -> Path:
    path.mkdir(parents=True)
    cfg = {"name": "ours", "seed": seed, "env": {"scenario": "random", "n_agents": n_agents}, "n_timesteps": 100}
    (path / "config.yml").write_text(yaml.safe_dump(cfg))
    row = {"config": "ours", "seed": seed, "n_agents": n_agents, "arrival_distance": 1.0, "episodes": 10,
           "success_rate": 1.0, "collision_rate": 0.0, "timeout_rate": 0.0, "avg_steps": 100.0, "min_separation": 1.0,
           "intervention_rate": 0.0}
    write_csv(path / EVAL_FILE, [row], list(row))
    return path


def test_tables_refuse_to_average_runs_that_are_not_seeds_of_one_config(tmp_path):
    a = _fake_evaluated_run(tmp_path / "a", 0, 4)
    b = _fake_evaluated_run(tmp_path / "b", 1, 6)
    with pytest.raises(ValueError, match=r"both named 'ours' but are not seeds of one configuration: env.n_agents \(4 vs 6\)"):
        build_tables([a, b], tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing half-written
    c = _fake_evaluated_run(tmp_path / "c", 1, 4)
    build_tables([a, c], tmp_path / "out")
    assert "| ours | 4 | 2 |" in (tmp_path / "out" / "tables.md").read_text()
    check_seed_group([(a, yaml.safe_load((a / "config.yml").read_text()))])  # one run: nothing to check


# --- registration ---------------------------------------------------------------------------------
def test_gymnasium_make_and_pettingzoo_import():
    env = gym.make("envs:gbsrl/CoopNavSingle-v0", scenario="random")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.spec.id == "gbsrl/CoopNavSingle-v0"
    from envs import coop_nav_v0

    par = coop_nav_v0.parallel_env(n_agents=2)
    assert len(par.reset(seed=0)[0]) == 2
