"""The policy alone: ``gbsrl evaluate --no-screen`` measures the safety a screened policy has learned."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gbsrl_sb3.run.evaluate import evaluate_run
from gbsrl_sb3.store.rundir import EVAL_FILE, EVAL_NOSCREEN_FILE, read_eval_file

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "runs"


def shipped(tmp_path: Path, config: str) -> Path:
    """A copy of the shipped seed-0 run of ``config`` without its evaluations and logs."""
    run = tmp_path / config
    shutil.copytree(SHIPPED / config / "seed0", run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    return run


@pytest.fixture
def ours(tmp_path) -> Path:
    return shipped(tmp_path, "ours")


def test_no_screen_evaluates_the_policy_alone_into_its_own_file(ours):
    screened = evaluate_run(ours, episodes=4, arrivals=[1.0], scenario="corridor")
    alone = evaluate_run(ours, episodes=4, arrivals=[1.0], scenario="corridor", screen=False)
    assert (ours / "eval_corridor.csv").is_file() and (ours / "eval_corridor_noscreen.csv").is_file()
    assert math.isnan(alone[0]["intervention_rate"]) and screened[0]["intervention_rate"] > 0
    assert screened[0]["collision_rate"] == 0.0
    assert alone[0]["collision_rate"] > 0.0  # this policy leans on its screen in the corridor's mouth
    assert not (ours / EVAL_FILE).exists()  # neither overwrote the run's own evaluation


def test_no_screen_on_the_cli_writes_eval_noscreen(ours):
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "evaluate", str(ours), "--episodes", "2", "--arrival",
                          "1.0", "--no-screen"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    (row,) = read_eval_file(ours / EVAL_NOSCREEN_FILE)
    assert row.config == "ours" and math.isnan(row.metrics["intervention_rate"])


def test_a_folder_output_keeps_screened_and_unscreened_files_apart(ours, tmp_path):
    from gbsrl_sb3.cli import main as gbsrl_main

    folder = tmp_path / "evals"  # not there yet: a path without .csv is a folder
    base = ["evaluate", str(ours), "--scenario", "corridor", "--episodes", "2", "--arrival", "1.0", "-o"]
    gbsrl_main([*base, str(folder)])
    gbsrl_main([*base, f"{folder}/", "--no-screen"])
    (screened,) = read_eval_file(folder / "eval_corridor.csv")
    (alone,) = read_eval_file(folder / "eval_corridor_noscreen.csv")
    assert screened.metrics["intervention_rate"] > 0 and math.isnan(alone.metrics["intervention_rate"])
    assert (folder / "config.yml").read_bytes() == (ours / "config.yml").read_bytes()  # gbsrl table reads the folder


def test_no_screen_on_a_run_without_a_screen_is_refused(tmp_path):
    run = shipped(tmp_path, "mappo")
    with pytest.raises(ValueError, match="trained without a screen"):
        evaluate_run(run, episodes=1, arrivals=[1.0], screen=False)


# --- issue 31: the steps the screen cannot verify are counted ---------------------------------------
def test_evaluation_counts_the_steps_the_screen_could_not_verify(ours):
    rows = evaluate_run(ours, episodes=3, arrivals=[1.0], scenario="corridor")
    (episodes,) = [p for p in ours.glob("eval_corridor_episodes.csv")]
    per_trial = [int(r["unverified"]) for r in __import__("csv").DictReader(episodes.open())]
    assert rows[0]["unverified_steps"] == sum(per_trial)
    (row,) = read_eval_file(ours / "eval_corridor.csv")
    assert row.metrics["unverified_steps"] == sum(per_trial)
    alone = evaluate_run(ours, episodes=1, arrivals=[1.0], scenario="corridor", screen=False)
    assert math.isnan(alone[0]["unverified_steps"])  # no screen, nothing to verify


def test_the_training_monitor_counts_unverified_steps(tmp_path):
    from gbsrl_sb3.run.config import load_config
    from gbsrl_sb3.run.train import train
    from gbsrl_sb3.store.rundir import read_monitor

    tiny = ["n_worlds=1", "hyperparams.n_steps=32", "hyperparams.batch_size=64", "hyperparams.n_epochs=1",
            "env.t_max=30", "policy_kwargs.d_model=16", "n_timesteps=256"]
    train(load_config(ROOT / "zoo" / "ours.yml", tiny), tmp_path / "run", progress_bar=False, verbose=0)
    monitor = read_monitor(tmp_path / "run", columns=("timesteps", "unverified"))
    values = monitor.columns["unverified"]
    assert len(values) and (values >= 0).all() and (values == values.round()).all()


# --- the liveness layer in the evaluation: its state is each trial's own ----------------------------
def test_an_escaping_screen_keeps_each_trials_state_in_the_evaluation():
    import dataclasses

    from gbsrl_sb3.run.build import load_trained
    from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, run_trials

    cfg, model = load_trained(SHIPPED / "ours" / "seed0")
    cfg = dataclasses.replace(cfg, env={"scenario": "corridor"}, screen={**cfg.screen, "liveness": "escape"})
    seeds = [EVAL_SEED_BASE + k for k in range(3)]
    together = run_trials(model, cfg, seeds, n_parallel=1)  # one world, reused: each new trial must start afresh
    alone = [run_trials(model, cfg, [seed], n_parallel=1)[0] for seed in seeds]
    assert [dataclasses.replace(t, trial=0) for t in together] == alone
    assert sum(t.interventions for t in together) > 0


def test_play_episode_plays_the_protocols_trial_and_shows_every_step():
    """One world played step by step (what the scripts that trace poses use) meets the trial that
    run_trials records for the same seed, and its hook sees every executed step."""
    import dataclasses

    import numpy as np

    from envs import coop_nav_v0
    from gbsrl_sb3.run.build import load_trained, make_controller
    from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, play_episode, run_trials, world_config

    cfg, model = load_trained(SHIPPED / "ours" / "seed0")
    cfg = dataclasses.replace(cfg, env={"scenario": "corridor"})
    seed = EVAL_SEED_BASE + 1
    [trial] = run_trials(model, cfg, [seed], n_parallel=1)
    env = coop_nav_v0.parallel_env(world_config(cfg))
    act = make_controller(model, cfg, env)
    screened: list[int] = []  # per step: screened robots that had not arrived

    def hook(env, step) -> None:
        screened.append(int(np.asarray(step.intervened)[~env.arrived].sum()))

    last = play_episode(env, act, seed, hook)
    assert last["outcome"] == trial.outcome and last["episode_length"] == trial.length == len(screened)
    assert sum(screened) == trial.interventions > 0


def test_the_controller_keeps_liveness_by_slot_and_resets_only_the_slots_asked():
    import dataclasses

    import numpy as np

    from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn

    cfg, model = load_trained(SHIPPED / "ours" / "seed0")
    cfg = dataclasses.replace(cfg, screen={**cfg.screen, "liveness": "escape"})
    world = make_env_fn(cfg)()
    obs, _ = world.reset(seed=3)
    rows = np.stack(list(obs.values()))
    act = make_controller(model, cfg, world)
    act.step(rows, index=np.arange(4))  # slots 0 .. 3
    kept = act.liveness.state.pose[:4].copy()
    act.step(rows, index=np.arange(4) + 8)  # slots 8 .. 11: the state grows to hold them, keeping 0 .. 3
    live = act.liveness.state
    assert live.rows >= 12 and np.abs(live.pose[8:12]).sum() > 0 and not np.abs(live.pose[4:8]).any()
    np.testing.assert_array_equal(live.pose[:4], kept)
    live.hold[8:12] = 5
    act.reset(np.arange(8, 10))
    assert (live.hold[8:10] == 0).all() and (live.hold[10:12] == 5).all()
    assert not np.abs(live.pose[8:10]).any() and np.abs(live.pose[10:12]).sum() > 0


def test_worlds_of_more_robots_than_row_slots_keep_their_own_liveness_state():
    """Rows of the K nearest robots (``max_neighbours``) let a world hold more robots than a row's
    n_max slots; the worlds stepped together must still keep one liveness state per robot: two
    worlds at once give the trials each gives alone."""
    import dataclasses

    from gbsrl_sb3.layout import ObsLayout
    from gbsrl_sb3.run.build import load_trained
    from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, run_trials
    from gbsrl_sb3.run.scale import with_layout

    cfg, model = load_trained(SHIPPED / "ours" / "seed0")
    assert cfg.screen["liveness"] == "escape"
    cfg = dataclasses.replace(cfg, env={"scenario": "random", "n_agents": 12, "max_neighbours": 7, "t_max": 150})
    with pytest.raises(ValueError, match=r"rebuild it for them with gbsrl_sb3.run.scale.with_layout"):
        run_trials(model, cfg, [EVAL_SEED_BASE], n_parallel=1)  # full rows' policy, nearest rows' world
    actor = with_layout(model.policy, ObsLayout(8, 36, nearest=True))  # the rows name their robots: one block more
    seeds = [EVAL_SEED_BASE + k for k in range(2)]
    together = run_trials(actor, cfg, seeds, n_parallel=2)
    alone = [run_trials(actor, cfg, [seed], n_parallel=1)[0] for seed in seeds]
    key = lambda t: (t.outcome, t.length, t.interventions, t.moving_steps, t.unverified)  # noqa: E731
    assert [key(t) for t in together] == [key(t) for t in alone]  # batched forward passes round apart in the 8th digit
    assert [t.team_return for t in together] == pytest.approx([t.team_return for t in alone])
    assert sum(t.interventions for t in together) > 0


# --- deploying with another screen than the one trained with -----------------------------------------
@pytest.fixture
def yields(tmp_path) -> Path:
    """The shipped run trained with the paper's screen and the intervention penalty (no liveness)."""
    return shipped(tmp_path, "ours_yield")


def test_screen_set_deploys_with_another_screen_into_its_own_file(yields):
    """The same trials with the liveness layer switched on at evaluation: more trials end in
    success in the door, none collides, and the files name the change; the tables skip them."""
    from gbsrl_sb3.store.rundir import read_scenario_evals

    trained = evaluate_run(yields, episodes=6, arrivals=[1.0], scenario="door")
    escape = evaluate_run(yields, episodes=6, arrivals=[1.0], scenario="door", screen_overrides={"liveness": "escape"})
    assert (yields / "eval_door_screen-liveness-escape.csv").is_file() and (yields / "eval_door.csv").is_file()
    assert escape[0]["collision_rate"] == trained[0]["collision_rate"] == 0.0
    assert escape[0]["success_rate"] > trained[0]["success_rate"]
    assert [r.metrics["success_rate"] for r in read_scenario_evals(yields)] == [trained[0]["success_rate"]]


def test_screen_set_names_a_bad_key_and_refuses_without_a_screen(yields):
    with pytest.raises(ValueError, match=r"--screen-set.*liveliness"):
        evaluate_run(yields, episodes=1, arrivals=[1.0], screen_overrides={"liveliness": "escape"})
    with pytest.raises(ValueError, match="no screen to change"):
        evaluate_run(yields, episodes=1, arrivals=[1.0], screen=False, screen_overrides={"liveness": "escape"})
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "evaluate", str(yields), "--episodes", "1", "--arrival",
                          "1.0", "--screen-set", "liveness"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode != 0 and "expected KEY=VALUE" in res.stderr
