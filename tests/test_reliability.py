"""Nothing lost, nothing silently wrong: run-dir ownership, resume, Ctrl-C, NaN, bad files and configs."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from envs import coop_nav_v0
from gbsrl_sb3 import cli
from gbsrl_sb3.report.tables import build_tables
from gbsrl_sb3.run.config import load_config
from gbsrl_sb3.run.train import train
from gbsrl_sb3.safety.cblf import CBLFConfig, screen
from gbsrl_sb3.safety.wrappers import CBLFActionWrapper, CBLFVecEnvWrapper
from gbsrl_sb3.store.models import checkpoints, model_timesteps
from gbsrl_sb3.store.rundir import RunDirBusy, RunDirLock, read_csv
from gbsrl_sb3.vec_env import make_vec_env

ROOT = Path(__file__).resolve().parents[1]
MAPPO = ROOT / "zoo" / "mappo.yml"
TINY = ["n_worlds=1", "hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1",
        "checkpoint_freq=128", "env.t_max=30", "policy_kwargs.d_model=16"]


def cfg_of(timesteps: int, *extra: str):
    return load_config(MAPPO, [*TINY, f"n_timesteps={timesteps}", *extra])


def gbsrl_popen(*args: str) -> subprocess.Popen:
    # the child starts with SIGINT's default action, as from a terminal, even when pytest was started in
    # the background of a shell without job control (which starts it with SIGINT ignored, and Python then
    # never raises KeyboardInterrupt)
    return subprocess.Popen([sys.executable, "-m", "gbsrl_sb3", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_for(predicate, timeout: float = 120.0) -> None:
    end = time.time() + timeout
    while not predicate():
        assert time.time() < end, "timed out"
        time.sleep(0.1)


# --- 1. one process per run dir ------------------------------------------------------------------
def test_the_lock_excludes_a_second_owner_and_dies_with_its_process(tmp_path):
    with RunDirLock(tmp_path / "run"), pytest.raises(RunDirBusy, match=f"in use by another process \\(pid {os.getpid()}\\)"):
        RunDirLock(tmp_path / "run").__enter__()
    code = (f"import time\nfrom gbsrl_sb3.store.rundir import RunDirLock\nRunDirLock({str(tmp_path / 'run2')!r}).__enter__()\n"
            "print('held', flush=True)\ntime.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(RunDirBusy):
        RunDirLock(tmp_path / "run2").__enter__()
    holder.kill()  # kill -9: no cleanup code runs
    holder.wait()
    with RunDirLock(tmp_path / "run2"):  # the OS released it
        pass


def test_two_trainings_on_one_run_dir_end_with_one_clean_run(tmp_path):
    run = tmp_path / "run"
    common = ["--run-dir", str(run), "--no-progress", "--set", "n_worlds=2", "--set", "checkpoint_freq=1000",
              *[a for s in TINY[1:4] for a in ("--set", s)]]
    first = gbsrl_popen("train", str(MAPPO), "--seed", "0", "--timesteps", "10000", *common)
    wait_for(lambda: bool(checkpoints(run)))
    # the second owner runs in this process (no import delay), so it meets the first one mid-training
    with pytest.raises(SystemExit, match="in use by another process") as refused:
        cli.main(["train", str(MAPPO), "--seed", "1", "--timesteps", "3000", *common])
    assert first.poll() is None, "the first training ended before the second one was tried"
    assert str(refused.value).startswith("gbsrl train: --run-dir:")
    _, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert yaml.safe_load((run / "config.yml").read_text())["seed"] == 0
    assert model_timesteps(run / "model.zip") >= 10000
    rollout = 16 * 2 * 4  # n_steps x worlds x robots: checkpoints are written between rollouts, after an update
    assert [t for t, _ in checkpoints(run)] == [-(-1000 * k // rollout) * rollout for k in range(1, 11)]
    rows = (run / "progress.csv").read_text().splitlines()
    assert len({line.count(",") for line in rows}) == 1  # one writer: every row has the header's fields
    assert not [p for p in run.iterdir() if p.name.endswith(".tmp")]


# --- 2. resume of finished runs ------------------------------------------------------------------
def test_resume_after_finish_is_a_no_op_then_continues_from_the_final_model(tmp_path, capsys):
    run = tmp_path / "run"
    train(cfg_of(256), run, progress_bar=False)
    (run / "eval.csv").write_text("config,n_agents\nmappo,4\n")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    train(cfg_of(256), run, resume=True, progress_bar=False)
    assert "already trained to 256 timesteps" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before  # nothing touched
    train(cfg_of(384), run, resume=True, progress_bar=False)
    seg = json.loads((run / "meta.json").read_text())["segments"]
    assert seg[-1]["resumed_from"] == 256 and model_timesteps(run / "model.zip") >= 384
    assert not (run / "eval.csv").exists() and (run / "eval.stale.csv").read_text().startswith("config")


def test_resume_skips_a_corrupt_newest_checkpoint(tmp_path):
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):  # stopped as by Ctrl-C once the 256 checkpoint exists
        _train_until(run, 256)
    (run / "model.zip").unlink()  # the interrupted model too: only the checkpoints are left
    newest = checkpoints(run)[-1][1]
    newest.write_bytes(newest.read_bytes()[:100])  # a truncated zip
    with pytest.warns(UserWarning, match=f"{newest.name} does not load.*falling back to model_128"):
        train(cfg_of(384), run, resume=True, progress_bar=False)
    assert json.loads((run / "meta.json").read_text())["segments"][-1]["resumed_from"] == 128


def _train_until(run: Path, timesteps: int) -> None:
    """Train with a callback that raises KeyboardInterrupt (as Ctrl-C does) once a checkpoint exists."""
    from gbsrl_sb3.run import train as train_module

    original = train_module.CheckpointAndLog._on_step

    def on_step(self):
        ok = original(self)
        if checkpoints(run) and checkpoints(run)[-1][0] >= timesteps:
            raise KeyboardInterrupt
        return ok

    train_module.CheckpointAndLog._on_step = on_step
    try:
        train(cfg_of(100_000), run, progress_bar=False, verbose=0)
    finally:
        train_module.CheckpointAndLog._on_step = original


# --- 3. Ctrl-C -----------------------------------------------------------------------------------
def test_sigint_saves_a_resumable_model_and_prints_one_line(tmp_path):
    run = tmp_path / "run"
    proc = gbsrl_popen("train", str(MAPPO), "--timesteps", "1000000", "--run-dir", str(run), "--no-progress",
                       *[a for s in TINY for a in ("--set", s)])
    wait_for(lambda: len(checkpoints(run)) >= 2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "Traceback" not in err
    assert err.strip().count("\n") == 0 and "interrupted" in err and "--resume" in err
    done = model_timesteps(run / "model.zip")
    seg = json.loads((run / "meta.json").read_text())["segments"][-1]
    assert seg["interrupted"] is True and seg["timesteps"] == done >= 256
    name = yaml.safe_load((run / "config.yml").read_text())["name"]  # the CLI named the run by its overrides
    assert name.startswith("mappo+n_worlds=1+")
    train(cfg_of(done + 128, f"name={name}"), run, resume=True, progress_bar=False)
    assert json.loads((run / "meta.json").read_text())["segments"][-1]["resumed_from"] == done


# --- 4. NaN actions ------------------------------------------------------------------------------
def test_nan_actions_are_screened_and_refused_by_the_env():
    cfg = CBLFConfig()
    ranges = np.full((3, cfg.n_beams), 3.5)
    v, w, intervened, h = screen(ranges, np.array([np.nan, 0.1, np.inf]), np.array([0.0, np.nan, -np.inf]), cfg)
    assert intervened[:2].all() and np.isfinite(v).all() and np.isfinite(w).all() and np.isfinite(h).all()
    assert v[2] == cfg.v_max and w[2] == cfg.w_min  # infinities saturate, as before

    env = coop_nav_v0.parallel_env("random", n_agents=3)
    env.reset(seed=0)
    actions = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    actions["robot_1"] = np.array([np.nan, 0.0], dtype=np.float32)
    with pytest.raises(ValueError, match=r"actions\['robot_1'\].*NaN"):
        env.step(actions)
    actions["robot_1"] = np.array([np.inf, -np.inf], dtype=np.float32)
    obs, *_ = env.step(actions)
    assert all(np.isfinite(o).all() for o in obs.values())


def test_nan_actions_never_reach_the_world_through_the_wrappers():
    single = CBLFActionWrapper(coop_nav_v0.single_robot_env("random"))
    single.reset(seed=0)
    obs, _, _, _, info = single.step(np.array([np.nan, np.nan], dtype=np.float32))
    assert info["cblf_intervened"] and np.isfinite(obs).all()

    venv = CBLFVecEnvWrapper(make_vec_env(lambda: coop_nav_v0.parallel_env("random", n_agents=3), 2, seed=0))
    venv.reset()
    actions = np.zeros((6, 2), dtype=np.float32)
    actions[4] = np.nan
    obs, rewards, _, infos = venv.step(actions)
    assert infos[4]["cblf_intervened"] and np.isfinite(obs).all() and np.isfinite(rewards).all()


@pytest.mark.parametrize("actions, match", [
    ({"robot_0": [0, 0], "robot_1": [0, 0], "robot_9": [0, 0]}, r"unknown agents \['robot_9'\]"),
    ({"robot_0": [0, 0, 0], "robot_1": [0, 0]}, r"actions\['robot_0'\]: expected shape \(2,\).*got \(3,\)"),
    ({"robot_0": [0, 0]}, r"no action for \['robot_1'\]"),
])
def test_bad_action_dicts_name_the_robot(actions, match):
    env = coop_nav_v0.parallel_env("random", n_agents=2)
    env.reset(seed=0)
    with pytest.raises((KeyError, ValueError), match=match):
        env.step({k: np.asarray(v, dtype=np.float32) for k, v in actions.items()})


# --- 5. NaN in files -----------------------------------------------------------------------------
@pytest.mark.parametrize("edit, match", [
    (("state: [1.0, 1.0, 0.0]", "state: [.nan, 1.0, 0.0]"), r"robot\[0\]\.state\[0\]: expected a finite number"),
    (("step_time: 0.1", "step_time: .nan"), r"world\.step_time: expected a finite number"),
    (("[[0.0, 0.0], [1.1, 0.0], [0.4, 0.9]]", "[[0.0, 0.0], [.nan, 0.0], [0.4, 0.9]]"),
     r"obstacle\[2\]\.shape\.vertices\[1\]\[0\]: expected a finite number"),
    (("number: 36", "number: 36.7"), r"sensors\[0\]\.number: expected a positive integer"),
])
def test_non_finite_numbers_in_irsim_files_are_errors(tmp_path, edit, match):
    text = (ROOT / "tests" / "data" / "irsim_world.yaml").read_text()
    assert edit[0] in text
    path = tmp_path / "w.yaml"
    path.write_text(text.replace(*edit, 1))
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env(str(path))


@pytest.mark.parametrize("overrides, match", [
    ({"dt": float("nan")}, "dt: expected a finite number"),
    ({"layout": "fixed", "fixed": {"robots": [{"start": [float("nan"), 1, 0], "goal": [2, 2]}]}},
     r"start\[0\]: expected a finite number"),
    ({"robot": {"radius": float("inf")}}, "radius: expected a finite number"),
])
def test_non_finite_numbers_in_scenarios_are_errors(overrides, match):
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env("random", **overrides)


# --- 6. tables: copies and mismatches -------------------------------------------------------------
def _evaluated(tmp_path: Path, name: str = "a", seed: int = 0, success: float = 0.9) -> Path:
    run = tmp_path / name
    run.mkdir()
    (run / "config.yml").write_text(yaml.safe_dump({"name": "ours", "seed": seed, "env": {"n_agents": 4}}))
    (run / "eval.csv").write_text("config,seed,n_agents,arrival_distance,success_rate,collision_rate,timeout_rate,avg_steps\n"
                                  f"ours,{seed},4,1.0,{success},0.0,{1 - success:.2f},100\n")
    return run


def test_a_copied_run_dir_is_one_seed(tmp_path):
    a = _evaluated(tmp_path)
    b = tmp_path / "copy"
    shutil.copytree(a, b)
    with pytest.warns(UserWarning, match="a copy; counted once"):
        paths = build_tables([a, b], tmp_path / "out")
    assert read_csv(paths["table1"])[0]["n_seeds"] == "1"
    (b / "eval.csv").write_text((b / "eval.csv").read_text().replace("0.9,", "0.5,"))
    with pytest.raises(ValueError, match="one seed cannot count twice"):
        build_tables([a, b], tmp_path / "out2")


def test_an_eval_csv_of_another_run_is_an_error(tmp_path):
    run = _evaluated(tmp_path, seed=0)
    (run / "config.yml").write_text(yaml.safe_dump({"name": "ours", "seed": 3, "env": {"n_agents": 4}}))
    with pytest.raises(ValueError, match=r"eval\.csv is of seed\(s\) \[0\] but config\.yml says seed 3"):
        build_tables([run], tmp_path / "out")
    (run / "config.yml").write_text(yaml.safe_dump({"name": "mappo", "seed": 0, "env": {"n_agents": 4}}))
    with pytest.raises(ValueError, match=r"says config 'ours' but config\.yml says 'mappo'"):
        build_tables([run], tmp_path / "out")
    assert not (tmp_path / "out").exists()


# --- 7, 8. bad configs: one line naming file and key, nothing written ------------------------------
@pytest.mark.parametrize("override, match", [
    ("env.width=0.5", "env: .*width/height"),
    ("hyperparams.gamma=abc", r"hyperparams\.gamma: must be a number in \[0, 1\]"),
    ("hyperparams.gamma=1.5", r"hyperparams\.gamma"),
    ("hyperparams.batch_size=-1", r"hyperparams\.batch_size: must be an integer >= 2"),
    ("hyperparams.n_steps=0", r"hyperparams\.n_steps"),
    ("hyperparams.n_epochs=0", r"hyperparams\.n_epochs"),
    ("hyperparams.learning_rate=fast", r"hyperparams\.learning_rate: must be a number > 0"),
    ("policy=MlpPolicyy", "policy: 'MlpPolicyy'.*did you mean 'MlpPolicy'"),
    ("policy_kwargs.actor=transformer", "policy_kwargs: actor='transformer'"),
    ("policy_kwargs={actor: attention, d_model: 63}", "policy_kwargs: .*n_heads must divide d_model"),
    ("screen.r_saf=0.3", "screen: unknown key 'r_saf'; did you mean 'r_safe'"),
    ("seed=-1", "seed: must be an integer in"),
    ("env.colour=null", "env: .*unknown key 'colour'"),
])
def test_bad_config_values_name_file_and_key(override, match):
    with pytest.raises((ValueError, TypeError), match=rf"mappo\.yml: {match}"):
        load_config(MAPPO, [*TINY, override])


def test_cuda_on_a_machine_without_it_is_an_error():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match="device: 'cuda' asked for, but torch sees no CUDA GPU"):
        load_config(MAPPO, [*TINY, "device=cuda"])


def test_cli_bad_config_writes_nothing(tmp_path):
    run = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "train", str(MAPPO), "--run-dir", str(run),
                          "--set", "env.width=2.0", "--set", "env.height=2.0"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0 and "mappo.yml: env: the first world cannot be built" in res.stderr
    assert not run.exists()
