"""The training toolkit end to end: zoo configs, run dirs, resume, evaluate / plot / table, bad input."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from envs import coop_nav_v0
from gbsrl_sb3.run.config import load_config
from gbsrl_sb3.run.monitor import WorldMonitor
from gbsrl_sb3.run.train import train
from gbsrl_sb3.store.models import checkpoints
from gbsrl_sb3.store.rundir import read_csv, read_monitor_rows
from gbsrl_sb3.vec_env import make_vec_env

ROOT = Path(__file__).resolve().parents[1]
ZOO = sorted((ROOT / "zoo").glob("*.yml"))
TINY = {  # a few hundred steps, whatever the algorithm
    "on_policy": ["hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1"],
    "off_policy": ["hyperparams.buffer_size=2000", "hyperparams.learning_starts=64", "hyperparams.batch_size=32",
                   "hyperparams.gradient_steps=1"],
}


def monitor_file(path: Path) -> tuple[dict, list[dict]]:
    """A monitor.csv's metadata and rows (as mappings of strings)."""
    raw = read_monitor_rows(path)
    return raw.metadata, raw.dicts()


def tiny(path: Path, timesteps: int = 256, **extra: str) -> list[str]:
    algo = yaml.safe_load(path.read_text())["algo"]
    sets = TINY["on_policy" if algo.endswith("PPO") else "off_policy"]  # PPO, MAPPO
    return [*sets, "n_worlds=1", f"n_timesteps={timesteps}", "checkpoint_freq=128", "env.t_max=30",
            "policy_kwargs.d_model=16" if algo.endswith("PPO") else "policy_kwargs.net_arch=[32, 32]",
            *[f"{k}={v}" for k, v in extra.items()]]


def gbsrl(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gbsrl_sb3", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def gbsrl_here(capsys, *args: str) -> subprocess.CompletedProcess:
    """``gbsrl ARGS`` in this process, without an interpreter's start-up: its exit code, stdout and
    stderr as the console script gives them (a ``SystemExit`` message goes to stderr)."""
    from gbsrl_sb3 import cli

    capsys.readouterr()
    code, message = 0, ""
    try:
        cli.main(list(args))
    except SystemExit as stop:
        code, message = (stop.code, "") if isinstance(stop.code, int) else (1, f"{stop.code}\n")
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out.out, out.err + message)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    """ours and mappo, trained with two seeds each for a few hundred steps, then evaluated."""
    out = {}
    base = tmp_path_factory.mktemp("runs")
    for name in ("ours", "mappo"):
        for seed in (0, 1):
            cfg = load_config(ROOT / "zoo" / f"{name}.yml", [*tiny(ROOT / "zoo" / f"{name}.yml", 384), f"seed={seed}"])
            run = base / name / f"seed{seed}"
            train(cfg, run, progress_bar=False)
            out[f"{name}{seed}"] = run
    return out


# --- every zoo config ----------------------------------------------------------------
@pytest.mark.parametrize("path", ZOO, ids=[p.stem for p in ZOO])
def test_every_zoo_config_trains_and_saves(path, tmp_path):
    cfg = load_config(path, tiny(path))
    final = train(cfg, tmp_path / "run", progress_bar=False)
    assert final.is_file() and (tmp_path / "run" / "config.yml").is_file()
    meta, rows = monitor_file(tmp_path / "run" / "monitor.csv")
    assert meta["n_agents"] == cfg.env.get("n_agents", 4)
    assert rows and all(r["outcome"] in ("success", "collision", "timeout") for r in rows)
    assert checkpoints(tmp_path / "run")
    saved = yaml.safe_load((tmp_path / "run" / "config.yml").read_text())
    assert saved["name"] == path.stem and saved["n_timesteps"] == 256


def test_zoo_baselines_explain_their_ma_variant():
    for name in ("mappo", "masac", "matd3", "maddpg"):
        text = (ROOT / "zoo" / f"{name}.yml").read_text()
        assert text.startswith("#") and ("differ" in text or name == "mappo")
        assert "parameter sharing" in text


# --- run dirs -------------------------------------------------------------------------
def test_run_dir_contents(trained):
    run = trained["ours0"]
    meta = json.loads((run / "meta.json").read_text())
    seg = meta["segments"][0]
    assert seg["commit"] and seg["versions"]["stable_baselines3"] and seg["timesteps"] >= 384
    rows = read_csv(run / "progress.csv")
    assert "screen/intervention_rate" in rows[-1] and float(rows[-1]["time/total_timesteps"]) >= 384
    _, episodes = monitor_file(run / "monitor.csv")
    rates = [float(e["intervention_rate"]) for e in episodes]
    assert all(0.0 <= r <= 1.0 for r in rates)


def test_resume_continues_timestep_count(tmp_path):
    path = ROOT / "zoo" / "mappo.yml"
    run = tmp_path / "run"
    train(load_config(path, tiny(path, 256)), run, progress_bar=False)
    with pytest.raises(FileExistsError, match="--resume"):
        train(load_config(path, tiny(path, 256)), run, progress_bar=False)
    train(load_config(path, tiny(path, 512)), run, resume=True, progress_bar=False)
    steps = [s for s, _ in checkpoints(run)]
    assert steps == [128, 256, 384, 512]
    seg = json.loads((run / "meta.json").read_text())["segments"]
    assert len(seg) == 2 and seg[1]["resumed_from"] == 256 and seg[1]["timesteps"] >= 512
    _, rows = monitor_file(run / "monitor.csv")
    t = [int(r["timesteps"]) for r in rows]
    assert t == sorted(t)
    assert (run / "progress.1.csv").is_file()  # the first segment's log is kept
    with pytest.raises(ValueError, match="seed"):
        train(load_config(path, [*tiny(path, 768), "seed=5"]), run, resume=True, progress_bar=False)


def test_resume_without_checkpoint(tmp_path):
    path = ROOT / "zoo" / "mappo.yml"
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(load_config(path, tiny(path)), tmp_path / "empty", resume=True, progress_bar=False)


def test_seeded_training_is_reproducible(tmp_path):
    path = ROOT / "zoo" / "mappo.yml"
    from stable_baselines3 import PPO

    params = []
    for k in range(2):
        final = train(load_config(path, tiny(path, 128)), tmp_path / f"r{k}", progress_bar=False)
        params.append(PPO.load(final).policy.state_dict())
    for key in params[0]:
        np.testing.assert_array_equal(params[0][key].numpy(), params[1][key].numpy())


# --- world monitor --------------------------------------------------------------------
def test_world_monitor_counts_each_world_episode_once():
    venv = WorldMonitor(make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=3, t_max=20), 2, seed=0), 3)
    venv.reset()
    episodes = 0
    for _ in range(45):
        _, _, dones, infos = venv.step(np.random.default_rng(0).uniform(-1, 1, (6, 2)))
        marked = [k for k, info in enumerate(infos) if "episode" in info]
        assert marked == [k for k in (0, 3) if dones[k]]
        episodes += len(marked)
    assert episodes == len(venv.episodes) >= 4
    assert venv.episodes[0]["l"] <= 20 and venv.timesteps == 45 * 6


def test_world_monitor_team_return_matches_env():
    venv = WorldMonitor(make_vec_env(lambda: coop_nav_v0.parallel_env(n_agents=2, t_max=15), 1, seed=0), 2)
    venv.reset()
    total = 0.0
    for _ in range(15):
        _, rew, dones, _ = venv.step(np.tile([-1.0, 0.0], (2, 1)))
        total += rew.mean()
    assert dones.all()
    assert venv.episodes[0]["r"] == pytest.approx(total, rel=1e-5)
    assert venv.episodes[0]["outcome"] == "timeout"


# --- evaluate / plot / table / render through the CLI ---------------------------------
def test_cli_evaluate_plot_table(trained, tmp_path, capsys):
    from PIL import Image

    for key, run in trained.items():  # the console script once, the others in this process
        argv = ("evaluate", str(run), "--episodes", "3", "--arrival", "1.0", "0.3", "--n-agents", "4", "5")
        res = gbsrl(*argv) if key == "ours0" else gbsrl_here(capsys, *argv)
        assert res.returncode == 0, res.stderr
        rows = read_csv(run / "eval.csv")
        pairs = [(r["n_agents"], r["arrival_distance"]) for r in rows]
        assert pairs == [("4", "1.0"), ("4", "0.3"), ("5", "1.0"), ("5", "0.3")]
        for r in rows:
            rates = [float(r[k]) for k in ("success_rate", "collision_rate", "timeout_rate")]
            assert sum(rates) == pytest.approx(1.0)
        trials = read_csv(run / "eval_episodes.csv")
        assert len(trials) == 12 and trials[0]["env_seed"] == trials[3]["env_seed"]
        if key.startswith("ours"):
            assert all(0 <= float(r["intervention_rate"]) <= 1 for r in rows)
    # identical scenarios across methods: the same env seeds
    a, b = read_csv(trained["ours0"] / "eval_episodes.csv"), read_csv(trained["mappo0"] / "eval_episodes.csv")
    assert [r["env_seed"] for r in a] == [r["env_seed"] for r in b]

    png = tmp_path / "curves.png"
    res = gbsrl_here(capsys, "plot", *map(str, trained.values()), "-o", str(png))
    assert res.returncode == 0, res.stderr
    with Image.open(png) as im:
        im.verify()

    res = gbsrl_here(capsys, "table", *map(str, trained.values()), "-o", str(tmp_path / "tables"))
    assert res.returncode == 0, res.stderr
    table = read_csv(tmp_path / "tables" / "table1.csv")
    assert {r["config"] for r in table} == {"ours", "mappo"}


def test_cli_render_gif(trained, tmp_path):
    from PIL import Image

    gif = tmp_path / "ep.gif"
    res = gbsrl("render", "--run-dir", str(trained["ours0"]), "--max-steps", "10", "-o", str(gif))
    assert res.returncode == 0, res.stderr
    with Image.open(gif) as im:
        assert im.n_frames >= 2
    res = gbsrl("render", "--scenario", "swap", "--max-steps", "4", "--every", "1", "--strip", str(tmp_path / "s.png"),
                "-o", str(tmp_path / "r.gif"))
    assert res.returncode == 0, res.stderr
    with Image.open(tmp_path / "r.gif") as gif, Image.open(tmp_path / "s.png") as im:
        assert im.size[1] == gif.size[1] and 4 * gif.size[0] // 2 < im.size[0] < 5 * gif.size[0]  # 5 frames, one legend


def test_cli_train_short(tmp_path):
    path = ROOT / "zoo" / "ours.yml"
    args = [a for s in tiny(path, 128) for a in ("--set", s)]
    res = gbsrl("train", str(path), "--run-dir", str(tmp_path / "run"), "--no-progress", *args)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "run" / "model.zip").is_file()


# --- bad input ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "edit, match",
    [
        ({"n_timestep": 5}, "unknown key 'n_timestep'; did you mean 'n_timesteps'"),
        ({"n_worlds": "four"}, "n_worlds: expected an integer"),
        ({"algo": "stable_baselines3.PPOO"}, "cannot import 'stable_baselines3.PPOO'"),
        ({"hyperparams": {"n_step": 64}}, "hyperparams: unknown key 'n_step'; did you mean 'n_steps'"),
        ({"env": {"scenario": "random", "n_agents": 12}}, "n_agents"),
        ({"env": {"scenario": "random", "reward": {"beta_x": 1}}}, "beta_x"),
        ({"screen": {"r_safe": 0.01}}, "screen"),
        ({"policy_kwargs": {"activation_fn": "torch.nn.Relu"}}, "activation_fn"),
        ({"hyperparams": {"verbose": 1}}, "hyperparams: unknown key 'verbose'"),
        ({"action_noise_std": 0.1}, "action_noise_std: gbsrl_sb3.algos.ppo.MAPPO takes no action noise"),
        ({"algo": "stable_baselines3.PPO", "policy_kwargs": {"value_norm": "running"}},
         "policy_kwargs.value_norm: only gbsrl_sb3.algos.ppo.MAPPO updates"),
        ({"policy_kwargs": {"critic_graph": "global"}}, "critic_graph='global' is not one of"),
        ({"policy_kwargs": {"value_norm": "popartt"}}, "did you mean 'popart'"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path, edit, match):
    data = yaml.safe_load((ROOT / "zoo" / "ours.yml").read_text())
    data.update(edit)
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises((ValueError, TypeError), match=match) as err:
        load_config(path)
    assert "bad.yml" in str(err.value)


def test_old_key_normalize_reward_is_read_as_scale_reward(tmp_path):
    data = yaml.safe_load((ROOT / "zoo" / "ours.yml").read_text())
    data["normalize_reward"] = data.pop("scale_reward")
    path = tmp_path / "old.yml"
    path.write_text(yaml.safe_dump(data))
    with pytest.warns(FutureWarning, match=r"'normalize_reward' is now called 'scale_reward'"):
        assert load_config(path).scale_reward is True


def test_old_key_n_envs_is_read_as_n_worlds(tmp_path):
    data = yaml.safe_load((ROOT / "zoo" / "ours.yml").read_text())
    data["n_envs"] = data.pop("n_worlds") // 2
    path = tmp_path / "old.yml"
    path.write_text(yaml.safe_dump(data))
    with pytest.warns(FutureWarning, match=r"old\.yml: 'n_envs' is now called 'n_worlds'"):
        assert load_config(path).n_worlds == 4
    data["n_worlds"] = 2
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="both 'n_envs' and 'n_worlds'"):
        load_config(path)


def test_a_run_dir_of_version_0_1_still_evaluates(tmp_path):
    """The committed run dir of 0.1 was written before the renames (n_envs, normalize_reward,
    gbsrl_sb3.policies) and before critic_graph: its R_c-only critic loads as critic_graph="comm"."""
    from gbsrl_sb3.run.build import load_trained

    run = ROOT / "results" / "random" / "before" / "ours" / "seed0"
    assert "n_envs" in (run / "config.yml").read_text()
    cfg, model = load_trained(run)
    assert cfg.n_worlds == 8 and cfg.scale_reward and type(model.policy).__module__ == "gbsrl_sb3.nn.policies"
    assert model.policy.critic_graph == "comm"


def test_missing_config_file_and_cli_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.yml"):
        load_config(tmp_path / "nope.yml")
    res = gbsrl("train", str(tmp_path / "nope.yml"))
    assert res.returncode != 0 and "nope.yml" in res.stderr and "Traceback" not in res.stderr
    res = gbsrl("train", str(ROOT / "zoo" / "ours.yml"), "--set", "hyperparams.n_step=3")
    assert res.returncode != 0 and "did you mean 'n_steps'" in res.stderr
    assert not (ROOT / "runs" / "ours").exists() or any((ROOT / "runs" / "ours").iterdir())  # nothing half-made


def test_resume_drops_a_row_cut_short_by_a_kill(tmp_path):
    path = ROOT / "zoo" / "mappo.yml"
    run = tmp_path / "run"
    train(load_config(path, tiny(path, 256)), run, progress_bar=False)
    with (run / "monitor.csv").open("a") as f:
        f.write("999,1.5")  # a kill in the middle of a row
    train(load_config(path, tiny(path, 384)), run, resume=True, progress_bar=False)
    _, rows = monitor_file(run / "monitor.csv")
    assert rows and all(None not in r.values() for r in rows)
    assert "999" not in [r["timesteps"] for r in rows]


def test_a_model_that_cannot_be_built_leaves_no_run_dir(tmp_path):
    path = ROOT / "zoo" / "ours.yml"
    with pytest.raises(ValueError, match=r"ours\.yml: policy_kwargs: actor='attn'.*did you mean 'attention'"):
        load_config(path, [*tiny(path), "policy_kwargs.actor=attn"])
    cfg = load_config(path, tiny(path))  # the same mistake past the config check: train() still leaves nothing
    cfg = dataclasses.replace(cfg, policy_kwargs={**cfg.policy_kwargs, "actor": "attn"})
    with pytest.raises(ValueError, match="did you mean 'attention'"):
        train(cfg, tmp_path / "run", progress_bar=False)
    assert not (tmp_path / "run").exists()


# --- validation during training and the best model (gbsrl train --eval-freq) ------------------------
def test_eval_freq_keeps_the_best_model_and_evaluate_takes_it(tmp_path, capsys):
    """RL Zoo's --eval-freq / --eval-episodes end to end: validation.csv, best_model.zip, evaluate --checkpoint best."""
    path, run = ROOT / "zoo" / "ours.yml", tmp_path / "run"
    sets = [a for s in tiny(path, 2048, checkpoint_freq=1024) for a in ("--set", s)]
    res = gbsrl("train", "ours", "--run-dir", str(run), "--no-progress", "--eval-freq", "512", "--eval-episodes", "2",
                *sets)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("validation at ") == 4 and "new best: best_model.zip" in res.stdout
    rows = read_csv(run / "validation.csv")
    assert [int(r["timesteps"]) for r in rows] == [512, 1024, 1536, 2048] and {r["episodes"] for r in rows} == {"2"}
    best = None
    for r in rows:  # a row is best when it beats every earlier one: success first, then the return
        key = (float(r["success_rate"]), float(r["team_return"]))
        assert r["best"] == ("1" if best is None or key > best else "0")
        best = key if r["best"] == "1" else best
    from gbsrl_sb3.store.models import model_timesteps

    last_best = max(int(r["timesteps"]) for r in rows if r["best"] == "1")
    assert model_timesteps(run / "best_model.zip") == last_best
    res = gbsrl_here(capsys, "evaluate", str(run), "--checkpoint", "best", "--episodes", "2", "--arrival", "1.0")
    assert res.returncode == 0, res.stderr
    assert len(read_csv(run / "eval_best_model.csv")) == 1 and not (run / "eval.csv").exists()
    res = gbsrl_here(capsys, "evaluate", str(run), "--checkpoint", "1024", "--episodes", "1", "--arrival", "1.0")
    assert res.returncode == 0 and (run / "eval_model_1024.csv").is_file(), res.stderr
    res = gbsrl_here(capsys, "evaluate", str(run), "--checkpoint", "999", "--episodes", "1")
    assert res.returncode != 0 and "checkpoints at: 1024, 2048" in res.stderr


def test_validation_changes_nothing_in_training_and_uses_seeds_of_its_own(tmp_path):
    from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE
    from gbsrl_sb3.run.train import MAX_VALIDATION_EPISODES, validation_seeds
    from gbsrl_sb3.run.tune import TUNE_SEED_BASE

    path = ROOT / "zoo" / "mappo.yml"
    cfg = load_config(path, tiny(path, 256))
    train(cfg, tmp_path / "plain", progress_bar=False)
    train(cfg, tmp_path / "validated", progress_bar=False, eval_freq=128, eval_episodes=2)
    assert len(read_csv(tmp_path / "validated" / "validation.csv")) == 2
    from stable_baselines3 import PPO

    a, b = (PPO.load(tmp_path / d / "model.zip").policy.state_dict() for d in ("plain", "validated"))
    for key in a:
        np.testing.assert_array_equal(a[key].numpy(), b[key].numpy())
    seeds = validation_seeds(MAX_VALIDATION_EPISODES)
    assert max(seeds) < EVAL_SEED_BASE and min(seeds) >= TUNE_SEED_BASE + 100_000  # neither the protocol's nor tuning's
    with pytest.raises(ValueError, match=r"--eval-episodes: must be an integer in 1 \.\. 100000, got 0"):
        train(cfg, tmp_path / "bad", eval_freq=128, eval_episodes=0)
    with pytest.raises(ValueError, match=r"--eval-freq: must be an integer >= 1"):
        train(cfg, tmp_path / "bad", eval_freq=0)
    assert not (tmp_path / "bad").exists()


def test_evaluate_checkpoint_best_without_a_best_model_says_how_to_keep_one():
    res = gbsrl("evaluate", str(ROOT / "results" / "runs" / "mappo" / "seed0"), "--checkpoint", "best")
    assert res.returncode != 0 and "best_model.zip does not exist" in res.stderr and "--eval-freq" in res.stderr
