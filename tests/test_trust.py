"""Files a user loads are data: a crafted model file runs no code, a resume counts only trained
steps, an interrupted write leaves nothing half-made behind."""

from __future__ import annotations

import base64
import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from gbsrl_sb3.run.build import build_vec_env, load_trained
from gbsrl_sb3.run.config import load_config, read_run_config_file
from gbsrl_sb3.run.train import train
from gbsrl_sb3.store.models import REWARD_STATS_ENTRY, checkpoints, clean_leftovers, model_data, read_reward_stats

ROOT = Path(__file__).resolve().parents[1]
MAPPO = ROOT / "zoo" / "mappo.yml"
N_STEPS, N_EPOCHS, ROWS = 16, 2, 4  # one world of four robots
ROLLOUT = N_STEPS * ROWS
TINY = ["n_worlds=1", f"hyperparams.n_steps={N_STEPS}", "hyperparams.batch_size=32", f"hyperparams.n_epochs={N_EPOCHS}",
        "checkpoint_freq=100", "env.t_max=30", "policy_kwargs.d_model=16"]
SHIPPED = ROOT / "results" / "runs"


# --- 1. a model file cannot run code -------------------------------------------------------------
class _Payload:
    """Unpickling this writes a file: the proof that a loader ran code from a model file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "the model file ran code"))


def _crafted_run(tmp_path: Path, source: Path, key: str) -> tuple[Path, Path]:
    """A copy of a shipped run dir whose model zip carries a cloudpickle payload under ``key``."""
    from stable_baselines3.common.save_util import cloudpickle

    run = tmp_path / "run"
    shutil.copytree(source, run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    marker = tmp_path / "pwned.txt"
    payload = {":type:": "<class 'object'>", ":serialized:": base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()}
    model = run / "model.zip"
    with zipfile.ZipFile(model) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data[key] = payload
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(model, "w") as archive:
        for name, blob in entries.items():
            archive.writestr(name, blob)
    return run, marker


@pytest.mark.parametrize("source", ["ours", "matd3", "masac"])
def test_a_payload_in_a_rebuilt_key_is_never_unpickled(tmp_path, source):
    run, marker = _crafted_run(tmp_path, SHIPPED / source / "seed0", "observation_space")
    _, model = load_trained(run)
    assert not marker.exists(), "loading the model ran code from the file"
    reference = load_trained(SHIPPED / source / "seed0")[1]
    assert model.observation_space == reference.observation_space
    rows = np.random.default_rng(0).normal(size=(8, model.observation_space.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(model.predict(rows, deterministic=True)[0], reference.predict(rows, deterministic=True)[0])


def test_a_payload_in_an_unknown_key_is_refused_unless_trusted(tmp_path):
    run, marker = _crafted_run(tmp_path, SHIPPED / "ours" / "seed0", "my_extra_object")
    with pytest.raises(ValueError, match=r"model\.zip: the model file holds pickled objects .*\(my_extra_object\).*--trust"):
        load_trained(run)
    assert not marker.exists()
    load_trained(run, trust=True)  # the user vouches for the file: SB3 unpickles it, and the payload runs
    assert marker.exists()


def test_export_refuses_the_crafted_file_too(tmp_path):
    pytest.importorskip("onnx")
    from gbsrl_sb3.export.exporter import export_run

    run, marker = _crafted_run(tmp_path, SHIPPED / "ours" / "seed0", "my_extra_object")
    with pytest.raises(ValueError, match="--trust"):
        export_run(run, tmp_path / "out" / "controller.onnx")
    assert not marker.exists() and not (tmp_path / "out").exists()


def test_the_loaded_model_is_the_one_sb3_would_load():
    """Rebuilding from config.yml gives the same policy as unpickling (on a file we made ourselves)."""
    from gbsrl_sb3.algos.ppo import MAPPO as Algo

    run = SHIPPED / "ours" / "seed0"
    _, model = load_trained(run)
    reference = Algo.load(run / "model.zip", device="cpu")
    assert type(model.policy) is type(reference.policy)
    for key, value in reference.policy.state_dict().items():
        assert torch.equal(model.policy.state_dict()[key], value), key
    assert model.num_timesteps == reference.num_timesteps and model.n_steps == reference.n_steps
    assert model.clip_range(1.0) == reference.clip_range(1.0) and model.lr_schedule(1.0) == reference.lr_schedule(1.0)


def test_a_corrupt_data_entry_names_the_file(tmp_path):
    bad = tmp_path / "model.zip"
    with zipfile.ZipFile(bad, "w") as archive:
        archive.writestr("data", "{not json")
    with pytest.raises(ValueError, match=r"model\.zip: not a readable SB3 model \(JSONDecodeError"):
        model_data(bad)


def test_old_class_paths_in_a_config_are_read_as_todays(tmp_path):
    path = tmp_path / "config.yml"
    text = (SHIPPED / "matd3" / "seed0" / "config.yml").read_text()
    path.write_text(text.replace("gbsrl_sb3.algos.matd3.", "gbsrl_sb3.algos.offpolicy."))
    cfg = read_run_config_file(path)
    assert (cfg.algo, cfg.policy) == ("gbsrl_sb3.algos.matd3.MATD3", "gbsrl_sb3.algos.matd3.MATD3Policy")
    zoo = tmp_path / "mine.yml"
    zoo.write_text("algo: gbsrl_sb3.algos.ppo.MAPPO\npolicy: gbsrl_sb3.policies.GraphActorCriticPolicy\n")
    with pytest.warns(FutureWarning, match=r"policy: 'gbsrl_sb3\.policies\.GraphActorCriticPolicy' is now "
                                           r"'gbsrl_sb3\.nn\.policies\.GraphActorCriticPolicy'"):
        assert load_config(zoo).policy == "gbsrl_sb3.nn.policies.GraphActorCriticPolicy"


# --- 3. a resume counts only what was trained on ---------------------------------------------------
class _StopAfterNewCheckpoint(BaseCallback):
    """Raises KeyboardInterrupt (as Ctrl-C does) at the first step after a checkpoint newer than ``after``."""

    def __init__(self, run: Path, after: int) -> None:
        super().__init__()
        self.run, self.after = run, after

    def _on_step(self) -> bool:
        if checkpoints(self.run) and checkpoints(self.run)[-1][0] > self.after:
            raise KeyboardInterrupt
        return True


def _updates_match_steps(path: Path) -> None:
    data = model_data(path)
    steps, updates = data["num_timesteps"], data["_n_updates"]
    assert steps % ROLLOUT == 0, f"{path.name}: {steps} steps is not a whole number of rollouts"
    assert updates == N_EPOCHS * steps // ROLLOUT, \
        f"{path.name}: {steps} steps counted, {updates // N_EPOCHS} rollouts trained"


def test_every_counted_step_was_trained_on_after_repeated_interruptions(tmp_path):
    run = tmp_path / "run"
    cfg = load_config(MAPPO, [*TINY, "n_timesteps=1200"])
    newest = 0
    for k in range(4):  # interrupted right after each of four checkpoints, then resumed
        with pytest.raises(KeyboardInterrupt):
            train(cfg, run, resume=newest > 0, progress_bar=False, verbose=0,
                  callback=_StopAfterNewCheckpoint(run, newest))
        newest = checkpoints(run)[-1][0]
        _updates_match_steps(run / "model.zip")  # the interrupted model: its rollout in progress is not counted
        if k % 2:
            (run / "model.zip").unlink()  # as after kill -9, which saves nothing: the resume takes the checkpoint
    train(cfg, run, resume=True, progress_bar=False, verbose=0)
    for _, path in checkpoints(run):
        _updates_match_steps(path)
    _updates_match_steps(run / "model.zip")
    assert model_data(run / "model.zip")["num_timesteps"] >= 1200
    segments = json.loads((run / "meta.json").read_text())["segments"]
    assert [s["resumed_from"] for s in segments] == [None, *[s["timesteps"] for s in segments[:-1]]]


def test_reward_statistics_ride_inside_the_model_zip(tmp_path):
    run = tmp_path / "run"
    train(load_config(MAPPO, [*TINY, "n_timesteps=128"]), run, progress_bar=False, verbose=0)
    stats = read_reward_stats(run / "model.zip")
    assert stats is not None and stats["count"] > 1 and stats["var"] > 0
    assert not list(run.rglob("*.pkl"))
    with zipfile.ZipFile(run / "model.zip") as archive, \
            np.load(io.BytesIO(archive.read(REWARD_STATS_ENTRY)), allow_pickle=False) as npz:
        assert sorted(npz.files) == sorted(stats)
    train(load_config(MAPPO, [*TINY, "n_timesteps=256"]), run, resume=True, progress_bar=False, verbose=0)
    assert read_reward_stats(run / "model.zip")["count"] > stats["count"]


def test_a_0_2_run_dir_with_a_statistics_pickle_resumes_only_when_trusted(tmp_path):
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    run = tmp_path / "run"
    cfg = load_config(MAPPO, [*TINY, "n_timesteps=128"])
    train(cfg, run, progress_bar=False, verbose=0)
    model = run / "model.zip"
    with zipfile.ZipFile(model) as archive:  # as version 0.2 wrote it: no statistics inside, a pickle beside
        entries = {n: archive.read(n) for n in archive.namelist() if n != REWARD_STATS_ENTRY}
    with zipfile.ZipFile(model, "w") as archive:
        for name, blob in entries.items():
            archive.writestr(name, blob)
    venv, _ = build_vec_env(cfg, 1, 0)
    norm = VecNormalize(venv, norm_obs=False)
    (run / "model_vecnormalize.pkl").write_bytes(pickle.dumps(norm))  # VecNormalize.save pickles it so
    more = load_config(MAPPO, [*TINY, "n_timesteps=256"])
    with pytest.raises(ValueError, match=r"model_vecnormalize\.pkl is a pickle .*--trust"):
        train(more, run, resume=True, progress_bar=False, verbose=0)
    train(more, run, resume=True, progress_bar=False, verbose=0, trust=True)
    assert read_reward_stats(model) is not None  # the new model carries them inside


# --- 6. leftovers of a killed write ----------------------------------------------------------------
def test_temporaries_and_orphan_statistics_are_cleaned_when_the_run_dir_is_next_opened(tmp_path):
    run = tmp_path / "run"
    train(load_config(MAPPO, [*TINY, "n_timesteps=128"]), run, progress_bar=False, verbose=0)
    left = [run / ".model.zip.k3j_x9.tmp", run / "checkpoints" / ".model_64.zip.abc123.tmp",
            run / "checkpoints" / "model_999_vecnormalize.pkl"]
    for path in left:
        path.write_bytes(b"x" * 100)
    keep = [run / "notes.tmp", run / "checkpoints" / f"{checkpoints(run)[0][1].stem}_vecnormalize.pkl"]
    for path in keep:
        path.write_bytes(b"mine")
    train(load_config(MAPPO, [*TINY, "n_timesteps=256"]), run, resume=True, progress_bar=False, verbose=0)
    assert not any(p.exists() for p in left)
    assert all(p.exists() for p in keep)
    assert clean_leftovers(run) == []


# --- 2. names cannot escape runs/ ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../../escape", "a/b", "..", "/tmp/abs", "back\\slash", ""])
def test_a_run_name_that_is_not_one_folder_is_refused(tmp_path, name):
    with pytest.raises(ValueError, match=r"mappo\.yml: name: .* cannot name a run"):
        load_config(MAPPO, [*TINY, f"name={name!r}"])
    bad = tmp_path / "bad.yml"
    bad.write_text(MAPPO.read_text() + f"\nname: {name!r}\n")
    with pytest.raises(ValueError, match=r"bad\.yml: name: .* cannot name a run"):
        load_config(bad)


def test_the_cli_and_the_sweep_make_no_dir_outside_runs(tmp_path):
    import subprocess
    import sys

    from gbsrl_sb3.run.sweep import SweepSpec, load_tasks

    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "train", str(MAPPO), "--set", "name=../../esc2",
                          "--timesteps", "64", *[a for s in TINY for a in ("--set", s)]],
                         cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode != 0 and "cannot name a run" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    tasks, failed = load_tasks(SweepSpec([MAPPO], [0], runs_root=tmp_path / "runs", sets=["name=../../esc3"]))
    assert not tasks and "cannot name a run" in failed[0].error  # the task fails before its run dir exists


# --- 5. write failures: one line naming the path, checked before the work --------------------------
def test_evaluate_checks_that_it_can_write_before_the_protocol(tmp_path):
    import os
    import time

    from gbsrl_sb3.run.evaluate import evaluate_run

    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")  # CI runs as root: the next test covers it there
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    t0 = time.time()
    with pytest.raises(PermissionError, match=r"ro/eval\.csv: cannot be written"):
        evaluate_run(SHIPPED / "ours" / "seed0", episodes=50, out=out / "eval.csv")
    assert time.time() - t0 < 20


def test_an_output_that_cannot_be_written_is_one_line_before_any_trial(tmp_path):
    import subprocess
    import sys
    import time

    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    t0 = time.time()
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "evaluate", str(SHIPPED / "ours" / "seed0"),
                          "--episodes", "100", "--out", str(blocker / "eval.csv")], capture_output=True, text=True)
    assert res.returncode != 0
    assert res.stderr.strip().count("\n") == 0, res.stderr  # one line, no traceback
    assert "file/eval.csv: cannot be written" in res.stderr
    assert time.time() - t0 < 60  # the 300 trials of the protocol would take minutes


def test_a_full_disk_is_one_line_naming_the_file(tmp_path):
    import subprocess
    import sys

    run = tmp_path / "run"
    args = [sys.executable, "-m", "gbsrl_sb3", "train", str(MAPPO), "--run-dir", str(run), "--timesteps", "128",
            "--no-progress", "--log-every", "-1", *[a for s in TINY for a in ("--set", s)]]
    res = subprocess.run(["bash", "-c", 'ulimit -f 64; exec "$@"', "_", *args], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("gbsrl train: ") and "File too large" in last and str(run) in last, res.stderr[-2000:]
    assert "Traceback" not in res.stderr


def test_a_corrupt_policy_file_is_one_line_naming_the_model(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(SHIPPED / "ours" / "seed0", run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    model = run / "model.zip"
    with zipfile.ZipFile(model) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    entries["policy.pth"] = entries["policy.pth"][: len(entries["policy.pth"]) // 3]
    with zipfile.ZipFile(model, "w") as archive:
        for name, blob in entries.items():
            archive.writestr(name, blob)
    with pytest.raises(ValueError, match=r"model\.zip: its weights do not load"):
        load_trained(run)


# --- 7. no silent half-rows -------------------------------------------------------------------------
def test_a_cut_eval_row_is_an_error_naming_file_and_line(tmp_path):
    from gbsrl_sb3.store.rundir import read_eval_file

    path = tmp_path / "eval.csv"
    lines = (SHIPPED / "ours" / "seed0" / "eval.csv").read_text().splitlines()
    cut = ",".join(lines[1].split(",")[:11])
    path.write_text("\n".join([lines[0], cut, *lines[2:]]) + "\n")
    width = len(lines[0].split(","))
    with pytest.raises(ValueError, match=rf"eval\.csv, line 2: 11 fields, the header has {width}: a cut or mangled row"):
        read_eval_file(path)


def test_progress_segments_read_as_one_history_after_a_resume(tmp_path):
    from gbsrl_sb3.store.rundir import PROGRESS_TIMESTEPS, progress_files, read_progress

    run = tmp_path / "run"
    cfg = load_config(MAPPO, [*TINY, "n_timesteps=1200"])
    with pytest.raises(KeyboardInterrupt):
        train(cfg, run, progress_bar=False, verbose=0, callback=_StopAt(420))
    (run / "model.zip").unlink()  # as after kill -9: the newest checkpoint is older than the last logged row
    train(cfg, run, resume=True, progress_bar=False, verbose=0)
    first, second = progress_files(run)
    resumed = json.loads((run / "meta.json").read_text())["segments"][1]["resumed_from"]
    overlap = [r for r in _csv_rows(first) if float(r[PROGRESS_TIMESTEPS]) > resumed]
    assert overlap, "the first segment logged past its resume point (the case being tested)"
    steps = [float(r[PROGRESS_TIMESTEPS]) for r in read_progress(run)]
    assert steps == sorted(steps) and len(steps) == len(set(steps))  # one row per logged point, in order
    assert len(steps) == len(_csv_rows(first)) - len(overlap) + len(_csv_rows(second))
    with first.open("a") as f:
        f.write("1,2")  # a cut last row
    with pytest.warns(UserWarning, match=r"progress\.1\.csv: dropping an incomplete last row"):
        assert len(read_progress(run)) == len(steps)


class _StopAt(BaseCallback):
    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.steps:
            raise KeyboardInterrupt
        return True


def _csv_rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open(newline="") as f:
        return list(csv.DictReader(f))


# --- 8. smaller ---------------------------------------------------------------------------------------
def test_a_minibatch_larger_than_the_rollout_is_refused():
    with pytest.raises(ValueError, match=r"hyperparams\.batch_size: 128 is larger than one rollout, .* = 16 x 1 x 4 = 64"):
        load_config(MAPPO, [*TINY, "hyperparams.batch_size=128"])


def test_a_run_dir_that_cannot_be_made_is_one_line_naming_it(tmp_path):
    import subprocess
    import sys

    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    res = subprocess.run([sys.executable, "-m", "gbsrl_sb3", "train", str(MAPPO), "--run-dir", str(blocker / "run"),
                          "--timesteps", "64", "--no-progress", *[a for s in TINY for a in ("--set", s)]],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("gbsrl train: ") and str(blocker) in line
