"""Hyperparameter tuning (gbsrl_sb3.run.tune): a tiny Optuna study end to end, a shared study,
search spaces (default, custom, bad), pruning, and the choice of the best trial."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
import time
import warnings
from pathlib import Path

import optuna
import pytest
import yaml

import gbsrl_sb3.run.tune as tune_module
from gbsrl_sb3.run.config import load_config
from gbsrl_sb3.run.evaluate import EVAL_SEED_BASE, evaluate_run
from gbsrl_sb3.run.tune import (
    TUNE_SEED_BASE,
    TiedTrialsWarning,
    choose_best,
    make_pruner,
    make_sampler,
    open_storage,
    tune,
)
from gbsrl_sb3.run.tune_space import Param, check_space, parse_space, read_space
from gbsrl_sb3.store.models import model_timesteps
from gbsrl_sb3.store.rundir import read_csv

ROOT = Path(__file__).resolve().parents[1]
MAPPO = ROOT / "zoo" / "mappo.yml"
TINY = ["n_worlds=1", "hyperparams.n_steps=16", "hyperparams.batch_size=64", "hyperparams.n_epochs=1", "env.t_max=30",
        "policy_kwargs.d_model=16", "checkpoint_freq=128"]
FAST = {"n_timesteps": 256, "eval_freq": 128, "eval_episodes": 2}  # 4 rows per step: evaluations at 128 and 256
SPACE = """\
hyperparams.learning_rate: {type: float, low: 1e-4, high: 1.0e-3, log: true}   # 1e-4: a string to YAML 1.1
hyperparams.clip_range: {type: categorical, choices: [0.1, 0.3]}
policy_kwargs:                 # nested form
  d_model: {type: categorical, choices: [8, 16]}
"""


def get(data: dict, dotted: str):
    for part in dotted.split("."):
        data = data[part]
    return data


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> dict:
    """A tiny study (2 trials, 256 timesteps each) with a custom space file, then 1 more trial by a second call."""
    out = tmp_path_factory.mktemp("tune")
    space = out / "space.yml"
    space.write_text(SPACE)
    kwargs = {"space": space, "study_name": "s", "out_dir": out, "sampler_seed": 0, **FAST}
    first = tune(MAPPO, 2, TINY, **kwargs)
    first_trials, first_rows = first.study.trials, read_csv(first.trials_csv)  # copies: the study object is live
    second = tune(MAPPO, 1, TINY, **kwargs)
    return {"out": out, "first_trials": first_trials, "first_rows": first_rows, "second": second, "kwargs": kwargs}


def test_a_tiny_study_makes_its_database_run_dirs_and_results(study):
    out, trials = study["out"], study["first_trials"]
    assert (out / "s.db").is_file()
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE] * 2
    for t in trials:
        run = out / "s" / f"trial_{t.number}"
        assert t.user_attrs["run_dir"] == str(run)
        assert model_timesteps(run / "model.zip") == 256 and (run / "monitor.csv").is_file()
        saved = yaml.safe_load((run / "config.yml").read_text())
        assert saved["name"] == f"s+trial{t.number}" and saved["n_timesteps"] == 256
        assert sorted(t.intermediate_values) == [128, 256]  # reported at every evaluation
        assert t.value == t.intermediate_values[256] and 0.0 <= t.value <= 1.0
    rows = study["first_rows"]
    assert [r["number"] for r in rows] == ["0", "1"] and {r["state"] for r in rows} == {"COMPLETE"}
    assert float(rows[0]["value"]) == trials[0].value


def test_the_custom_space_file_is_honoured(study):
    keys = {"hyperparams.learning_rate", "hyperparams.clip_range", "policy_kwargs.d_model"}
    for t in study["second"].study.trials:
        assert set(t.params) == keys
        saved = yaml.safe_load(Path(t.user_attrs["run_dir"], "config.yml").read_text())
        assert 1e-4 <= saved["hyperparams"]["learning_rate"] <= 1e-3
        assert saved["hyperparams"]["clip_range"] in (0.1, 0.3) and saved["policy_kwargs"]["d_model"] in (8, 16)
        assert saved["hyperparams"]["n_epochs"] == 1  # the study's overrides stay
        for key in keys:
            assert get(saved, key) == t.params[key]
    assert keys <= set(study["first_rows"][0])  # one trials.csv column per tuned key


def test_best_yml_is_the_best_trial_and_loads(study):
    result = study["second"]
    assert result.best.number == choose_best(result.study.trials).number
    cfg = load_config(result.best_config)  # what `gbsrl train best.yml` does
    assert cfg.name == "s+tuned"
    assert cfg.n_timesteps == load_config(MAPPO).n_timesteps  # the config's own budget, not the tuning one
    assert cfg.hyperparams["n_steps"] == 16  # the study's overrides
    for key, value in result.best.params.items():
        assert get(cfg.to_dict(), key) == value


def test_a_second_call_adds_trials_to_the_same_study(study):
    out, second = study["out"], study["second"]
    assert len(second.study.trials) == 3
    assert len(optuna.load_study(study_name="s", storage=f"sqlite:///{out / 's.db'}").trials) == 3
    assert (out / "s" / "trial_2" / "model.zip").is_file()
    assert [r["number"] for r in read_csv(second.trials_csv)] == ["0", "1", "2"]
    assert second.study.trials[2].params != second.study.trials[0].params  # the same seed does not replay trial 0


def test_trial_run_dirs_are_normal_run_dirs(study):
    rows = evaluate_run(study["out"] / "s" / "trial_0", episodes=2, arrivals=(1.0,))
    assert len(rows) == 1 and 0.0 <= rows[0]["success_rate"] <= 1.0


def test_a_study_refuses_another_configuration(study):
    kwargs = {**study["kwargs"], "n_timesteps": 128}
    with pytest.raises(ValueError, match=r"tunes another configuration.*n_timesteps"):
        tune(MAPPO, 1, TINY, **kwargs)
    with pytest.raises(ValueError, match=r"tunes another configuration.*eval_episodes"):
        tune(MAPPO, 1, TINY, **{**study["kwargs"], "eval_episodes": 3})
    assert len(optuna.load_study(study_name="s", storage=f"sqlite:///{study['out'] / 's.db'}").trials) == 3


# --- pruning -------------------------------------------------------------------------------------
class PruneAll(optuna.pruners.BasePruner):
    def prune(self, study, trial) -> bool:
        return True


def test_pruning_stops_a_trial_at_its_first_evaluation(tmp_path):
    space = {"hyperparams.learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}
    with pytest.raises(ValueError, match=r"no trial has finished yet \(1 pruned\)"):
        tune(MAPPO, 1, TINY, space=space, pruner=PruneAll(), study_name="p", out_dir=tmp_path, n_timesteps=512,
             eval_freq=128, eval_episodes=2)
    (trial,) = optuna.load_study(study_name="p", storage=f"sqlite:///{tmp_path / 'p.db'}").trials
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert list(trial.intermediate_values) == [128]
    # training stopped there, not at 512; the rollout the pruning cut short was never trained on, so it is not counted
    assert model_timesteps(tmp_path / "p" / "trial_0" / "model.zip") == 128 - 64
    assert [r["state"] for r in read_csv(tmp_path / "p" / "trials.csv")] == ["PRUNED"]
    assert not (tmp_path / "p" / "best.yml").exists()


def test_pruner_and_sampler_names():
    median = make_pruner("median", 5, 3000, 100)
    assert isinstance(median, optuna.pruners.MedianPruner) and median._n_warmup_steps == 1000
    assert isinstance(make_pruner("none", 5, 3000, 100), optuna.pruners.NopPruner)
    assert isinstance(make_sampler("tpe", 5, 0), optuna.samplers.TPESampler)
    with pytest.raises(ValueError, match=r"--pruner: 'medain'.*did you mean 'median'"):
        make_pruner("medain", 5, 3000, 100)
    with pytest.raises(ValueError, match="--sampler"):
        make_sampler("grid", 5, 0)


# --- search spaces -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["mappo", "ours", "masac", "matd3", "maddpg"])
def test_default_spaces_give_valid_configurations(name):
    path = ROOT / "zoo" / f"{name}.yml"
    cfg = load_config(path)
    space, where = read_space(None, cfg)
    check_space(space, path, [], where)  # every bound and choice loads
    algo_takes = set(inspect.signature(__import__("gbsrl_sb3.run.config").run.config.import_path(cfg.algo, "a")
                                       .__init__).parameters)
    assert all(k.split(".", 1)[1] in algo_takes for k in space if k.startswith("hyperparams."))
    if name in ("mappo", "ours"):
        rows = cfg.hyperparams["n_steps"] * cfg.n_worlds * cfg.env["n_agents"]
        assert space["hyperparams.batch_size"].choices == (rows, rows // 2, rows // 4, rows // 8)
        assert {"hyperparams.n_epochs", "hyperparams.clip_range", "hyperparams.gae_lambda"} <= set(space)
    else:
        assert {"hyperparams.tau", "hyperparams.train_freq"} <= set(space)
        assert ("action_noise_std" in space) == (cfg.action_noise_std is not None)


@pytest.mark.parametrize("text, match", [
    ("hyperparms.learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3}",
     "unknown config key 'hyperparms'; did you mean 'hyperparams'"),
    ("hyperparams.lr: {type: float, low: 1.0e-5, high: 1.0e-3}", "has no hyperparameter 'lr'"),
    ("hyperparams.learning_rate: {type: uniform, low: 1.0e-5, high: 1.0e-3}", r"learning_rate\.type: 'uniform'"),
    ("hyperparams.n_epochs: {type: int, low: 1, hihg: 5}", "unknown key 'hihg'; did you mean 'high'"),
    ("hyperparams.learning_rate: {type: float, low: 1.0e-3, high: 1.0e-5}", "low .* is above high"),
    ("hyperparams.learning_rate: {type: float, low: 0, high: 1.0e-3, log: true}", "log: true needs low > 0"),
    ("hyperparams.n_epochs: {type: int, low: 1.5, high: 5}", r"n_epochs\.low: expected an integer"),
    ("hyperparams.n_epochs: {type: categorical, choices: []}", "choices: expected a non-empty list"),
    ("hyperparams.n_epochs: 5", "expected a mapping with a 'type'"),
    ("seed: {type: int, low: 0, high: 9}", "seed cannot be tuned"),
    ("hyperparams: {}", r"hyperparams: expected hyperparams\.<key>"),
    ("hyperparams.gamma: {type: float, low: 0.9, high: 1.5}",
     r"hyperparams\.gamma: 1\.5 does not give a valid configuration: .*mappo\.yml: hyperparams\.gamma: must be"),
    ("policy_kwargs.actor: {type: categorical, choices: [mlp, transformer]}", r"policy_kwargs\.actor: 'transformer' does not"),
])
def test_a_bad_space_file_names_the_file_and_key(tmp_path, text, match):
    space = tmp_path / "bad_space.yml"
    space.write_text(text + "\n")
    with pytest.raises(ValueError, match=match) as err:
        tune(MAPPO, 1, TINY, space=space, out_dir=tmp_path, **FAST)
    assert str(space) in str(err.value)
    assert not list(tmp_path.glob("*.db"))  # nothing made before the input is checked


def test_bad_arguments_fail_before_anything_is_made(tmp_path):
    with pytest.raises(ValueError, match="--trials: must be an integer >= 1, got 0"):
        tune(MAPPO, 0, TINY, out_dir=tmp_path)
    with pytest.raises(FileNotFoundError, match=r"no_such\.yml"):
        tune(tmp_path / "no_such.yml", 1, out_dir=tmp_path)
    with pytest.raises(ValueError, match=r"mappo\.yml: hyperparams: unknown key 'n_step'"):
        tune(MAPPO, 1, ["hyperparams.n_step=16"], out_dir=tmp_path)
    with pytest.raises(ValueError, match="--study-name"):
        tune(MAPPO, 1, TINY, study_name="a/b", out_dir=tmp_path)
    with pytest.raises(ValueError, match="--storage"):
        open_storage(tmp_path / "study.txt")
    assert not list(tmp_path.iterdir())


def test_non_scalar_choices_round_trip_through_optuna():
    cfg = load_config(MAPPO)
    space = parse_space({"policy_kwargs.net_arch": {"type": "categorical", "choices": [[32, 32], {"pi": [64]}]}}, cfg)
    param = space["policy_kwargs.net_arch"]
    assert param.labels == ("[32, 32]", "{pi: [64]}")  # what Optuna stores
    seen = []
    optuna.create_study(sampler=optuna.samplers.RandomSampler(0)).optimize(
        lambda trial: seen.append(param.suggest(trial)) or 0.0, n_trials=8)
    assert all(v in ([32, 32], {"pi": [64]}) for v in seen) and len({repr(v) for v in seen}) == 2


def test_choose_best_breaks_ties_by_fewer_collisions():
    study = optuna.create_study(direction="maximize")
    for value, collisions in ((0.5, 0.3), (0.7, 0.2), (0.7, 0.1), (0.7, 0.1), (0.2, 0.0)):
        study.add_trial(optuna.trial.create_trial(value=value, user_attrs={"collision_rate": collisions}))
    study.add_trial(optuna.trial.create_trial(state=optuna.trial.TrialState.PRUNED, intermediate_values={1: 0.9}))
    assert choose_best(study.trials).number == 2  # 0.7 with 0.1 collisions; the earlier of two equal ones
    assert choose_best(study.trials[-1:]) is None



def fake_training(success: list[float], collisions: list[float]):
    """A train_with_callback that trains nothing: trial k ends with these rates."""
    def train(cfg, run_dir, evaluator, command):
        k = int(run_dir.name.removeprefix("trial_"))
        evaluator.last = {"success_rate": success[k], "collision_rate": collisions[k], "timeout_rate": 0.0}
        evaluator.last_step = cfg.n_timesteps
        return run_dir
    return train


@pytest.mark.parametrize("success, collisions, why", [
    ([0.0, 0.0, 0.0], [0.2, 0.1, 0.3], "trial 1 only by fewer collisions"),
    ([0.5, 0.5, 0.5], [0.1, 0.1, 0.1], "trial 0 only as the earliest"),
])
def test_a_study_whose_trials_all_tie_warns(tmp_path, monkeypatch, success, collisions, why):
    monkeypatch.setattr(tune_module, "train_with_callback", fake_training(success, collisions))
    space = {"hyperparams.learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}
    with pytest.warns(TiedTrialsWarning, match=rf"study 't': all 3 finished trials have the same success rate "
                                               rf"\({success[0]:.0%}\).*told nothing.*best.yml is {why}.*--timesteps"):
        result = tune(MAPPO, 3, TINY, space=space, study_name="t", out_dir=tmp_path, **FAST)
    assert result.best.number == int(why.split()[1])


def test_a_study_whose_trials_differ_does_not_warn(tmp_path, monkeypatch):
    monkeypatch.setattr(tune_module, "train_with_callback", fake_training([0.0, 0.0, 0.25], [0.1] * 3))
    space = {"hyperparams.learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", TiedTrialsWarning)
        assert tune(MAPPO, 3, TINY, space=space, study_name="t", out_dir=tmp_path, **FAST).best.number == 2
        assert tune(MAPPO, 1, TINY, space=space, study_name="u", out_dir=tmp_path, **FAST).best.number == 0  # one trial


def test_tuning_seeds_are_not_the_evaluation_seeds():
    assert TUNE_SEED_BASE + 100_000 <= EVAL_SEED_BASE and TUNE_SEED_BASE > 2**16  # nor the training seeds


def test_param_spec_round_trips():
    p = Param("hyperparams.learning_rate", "float", 1e-5, 1e-3, log=True)
    assert parse_space({p.key: p.spec()}, load_config(MAPPO))[p.key] == p


# --- several processes on one new study ----------------------------------------------------------
RACER = """
import json, sys, time
from pathlib import Path
import optuna
import gbsrl_sb3.run.tune as tune_module
out, me, args = Path(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3])

def together(tag):  # returns in both processes at the same moment
    (out / f"{tag}_{me}").touch()
    deadline = time.time() + 120
    while len(list(out.glob(f"{tag}_*"))) < 2:
        if time.time() > deadline:
            sys.exit(f"{tag}: the other process did not get there")
        time.sleep(0.0005)

for k in range(args["rounds"]):  # the bare storage: both create its tables at once
    together(f"ready{k}")
    optuna.create_study(storage=tune_module.open_storage(out / f"bare{k}.db"), study_name="bare", load_if_exists=True)

make_pruner = tune_module.make_pruner

def at_once(*a):  # the last step before tune() opens the study: both processes leave it together
    together("tune")
    return make_pruner(*a)

tune_module.make_pruner = at_once
result = tune_module.tune(args["config"], 1, args["overrides"], space=args["space"], study_name="race", out_dir=out,
                          n_timesteps=64, eval_freq=64, eval_episodes=1)
"""


def test_two_processes_start_one_new_study_at_the_same_moment(tmp_path):
    """Both create the database at once (its tables, the study, its identity): both run their trial."""
    args = json.dumps({"config": str(MAPPO), "overrides": TINY, "rounds": 4,
                       "space": {"hyperparams.learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}})
    logs = [tmp_path / f"process{k}.txt" for k in range(2)]
    procs = [subprocess.Popen([sys.executable, "-c", RACER, str(tmp_path), str(k), args], stdout=log.open("w"),
                              stderr=subprocess.STDOUT) for k, log in enumerate(logs)]
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:  # until both end, or one fails (the other would wait for it)
        codes = [p.poll() for p in procs]
        if None not in codes or any(codes):
            break
        time.sleep(0.2)
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait()
    # before the fix: "table studies already exists" (or a UNIQUE constraint) in one of them
    assert [p.returncode for p in procs] == [0, 0], "\n".join(log.read_text()[-2000:] for log in logs)
    for k in range(4):
        assert len(optuna.load_study(study_name="bare", storage=f"sqlite:///{tmp_path / f'bare{k}.db'}").trials) == 0
    trials = optuna.load_study(study_name="race", storage=f"sqlite:///{tmp_path / 'race.db'}").trials
    assert sorted(t.number for t in trials) == [0, 1]
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert all((tmp_path / "race" / f"trial_{k}" / "model.zip").is_file() for k in range(2))
