"""The ``gbsrl`` command (also ``python -m gbsrl_sb3``): train, tune, evaluate, sweep, export, plot, table, render, list."""

from __future__ import annotations

import argparse
import os
import re
import shlex
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from gbsrl_sb3 import __version__

ZOO = Path(__file__).resolve().parents[1] / "zoo"
"""The zoo of the source tree (``gbsrl list``); configs are given by path anyway."""
TRUST_HELP = ("let SB3 unpickle what a model file holds beyond what config.yml rebuilds (unpickling runs code from "
              "the file): only for run dirs you made yourself (docs/design.md, 'Model files are data')")


def zoo_config(name: str) -> Path:
    """A config argument as a file: a path as given, or the name of a zoo config (``ours`` -> ``zoo/ours.yml``).

    :param name: what the user typed
    :return: the file (a missing one is reported by the loader, with the zoo's names)
    """
    path = Path(name)
    if path.exists() or path.suffix in (".yml", ".yaml") or len(path.parts) > 1:
        return path
    for candidate in (ZOO / f"{name}.yml", ZOO / f"{name}.yaml"):
        if candidate.is_file():
            return candidate
    names = sorted(p.stem for p in ZOO.glob("*.yml"))
    raise FileNotFoundError(f"{name}: neither a config file nor a zoo config (gbsrl list: {', '.join(names)})")


def _train(args: argparse.Namespace) -> None:
    import dataclasses

    from gbsrl_sb3.run.config import load_config, override_name
    from gbsrl_sb3.run.train import train
    from gbsrl_sb3.store.models import model_timesteps
    from gbsrl_sb3.store.rundir import MODEL_FILE

    overrides = list(args.set)
    if args.timesteps is not None:
        overrides.append(f"n_timesteps={args.timesteps}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.tensorboard_log is not None:
        overrides.append(f"hyperparams.tensorboard_log={args.tensorboard_log}")
    cfg = load_config(zoo_config(args.config), overrides)
    name = override_name(cfg.name, list(args.set))
    if name != cfg.name:  # a run with other settings than its zoo file gets a name that says so
        cfg = dataclasses.replace(cfg, name=name)
        print(f"run name: {name} (from the --set overrides; --set name=... to choose one)")
    run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / cfg.name / f"seed{cfg.seed}"
    command = "gbsrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        final = train(cfg, run_dir, resume=args.resume, progress_bar=not args.no_progress and sys.stdout.isatty(),
                      command=command, log_every=None if args.log_every < 0 else args.log_every, sb3_log=args.sb3_log,
                      trust=args.trust, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes)
    except KeyboardInterrupt:
        saved = run_dir / MODEL_FILE
        done = f"{model_timesteps(saved)} timesteps saved in {saved}" if saved.is_file() else "nothing saved"
        raise SystemExit(f"gbsrl train: interrupted; {done}; continue with --resume") from None
    print(f"{cfg.name}: {model_timesteps(final)} timesteps, model in {final}")


def _tune(args: argparse.Namespace) -> None:
    import warnings

    try:
        from gbsrl_sb3.run.tune import TiedTrialsWarning, show_space, tied_trials, tune
    except ImportError as err:
        raise SystemExit(f"gbsrl tune: needs Optuna ({err}); pip install 'gbsrl-sb3[tune]'") from None

    if args.show_space:
        print(show_space(zoo_config(args.config), args.set, args.space), end="")
        return
    command = "gbsrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TiedTrialsWarning)  # printed below, as one line
            result = tune(zoo_config(args.config), args.trials, args.set, space=args.space, storage=args.storage,
                          study_name=args.study_name, n_timesteps=args.timesteps, eval_freq=args.eval_freq,
                          eval_episodes=args.eval_episodes, sampler=args.sampler, pruner=args.pruner,
                          n_startup_trials=args.n_startup_trials, sampler_seed=args.sampler_seed,
                          out_dir=args.out_dir, timeout=args.timeout, command=command)
    except KeyboardInterrupt:
        raise SystemExit("gbsrl tune: interrupted; the study keeps its finished trials (trials.csv and best.yml "
                         "are up to date); the same command adds more") from None
    best, trials = result.best, result.study.trials
    states = {s: sum(t.state.name == s for t in trials) for s in ("COMPLETE", "PRUNED", "FAIL")}
    print(f"study {result.study.study_name}: {len(trials)} trials ({states['COMPLETE']} complete, "
          f"{states['PRUNED']} pruned, {states['FAIL']} failed); {result.trials_csv}")
    print(f"best: trial {best.number}, success {best.value:.0%}, collisions "
          f"{best.user_attrs.get('collision_rate', float('nan')):.0%}, {best.user_attrs.get('run_dir')}")
    for key, value in best.params.items():
        print(f"  {key}: {value}")
    print(f"train it: gbsrl train {result.best_config}")
    tie = tied_trials(trials, best)
    if tie:
        print(f"warning: study {result.study.study_name}: {tie}")


def _expand_suite(names: list[str]) -> list[str]:
    """``--scenario`` names with ``suite`` replaced by the components of ``envs/scenarios/suite.yaml``."""
    from envs.scenario import load_scenario

    suite = [item.scenario for item in load_scenario("suite").mixture] if "suite" in names else []
    return [s for name in names for s in (suite if name == "suite" else [name])]


def checkpoint_arg(run_dir: str | Path, checkpoint: str | None) -> str | None:
    """``--checkpoint`` as :func:`gbsrl_sb3.run.evaluate.resolve_checkpoint` takes it: ``best`` is the
    run's ``best_model.zip`` (``gbsrl train --eval-freq``), anything else is passed on.

    :param run_dir: the run dir
    :param checkpoint: the argument (a timestep count, a model file, ``best``), or None
    :raises FileNotFoundError: for ``best`` when the run kept no best model
    """
    from gbsrl_sb3.run.train import BEST_MODEL_FILE

    if checkpoint != "best":
        return checkpoint
    path = Path(run_dir) / BEST_MODEL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"--checkpoint best: {path} does not exist; a run keeps its best model when trained "
                                "with --eval-freq N")
    return str(path)


class CellProgress:
    """Progress within an evaluation cell on stderr: on a terminal one line rewritten in place, else
    (a redirected log) one line every ``every`` seconds, as ``gbsrl train`` logs.

    :param every: seconds between two lines in a log (None: none); a terminal is refreshed at most 4 times a second
    :param live: rewrite one line in place (stderr is a terminal and the progress is not hidden)
    :param stream: where the lines go (default: stderr)
    """

    def __init__(self, every: float | None, live: bool, stream: Any = None) -> None:
        self.every, self.live, self.stream = every, live, stream or sys.stderr
        self.cell, self.cells = 1, 1
        self._t0 = self._last = time.time()
        self._shown = 0

    def start(self, cell: int, cells: int) -> None:
        """A new cell starts: clear the live line and restart the clock.

        :param cell: its number, from 1
        :param cells: cells of the evaluation
        """
        self.clear()
        self.cell, self.cells = cell, cells
        self._t0 = self._last = time.time()

    def __call__(self, done: int, total: int) -> None:
        """One more trial of the running cell has ended (:func:`gbsrl_sb3.run.evaluate.evaluate_run`'s ``trial_progress``).

        :param done: trials finished in the cell
        :param total: trials of the cell
        """
        now = time.time()
        due = (now - self._last >= 0.25) if self.live else (self.every is not None and now - self._last >= self.every)
        if not due or done == total:
            return
        self._last = now
        line = f"  cell {self.cell}/{self.cells}: {done}/{total} trials, {now - self._t0:.0f}s"
        if self.live:
            self.stream.write("\r" + line.ljust(self._shown))
            self._shown = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def clear(self) -> None:
        """Remove the live line (before a cell's row is printed)."""
        if self.live and self._shown:
            self.stream.write("\r" + " " * self._shown + "\r")
            self.stream.flush()
            self._shown = 0


def irsim_world_for(scenario: str, folder: Path) -> str:
    """The world file ir-sim runs for ``--sim irsim --scenario``: the file itself, or, when robots of
    it carry no LiDAR, a copy in ``folder`` (same name) in which they carry the LiDAR this env gives
    them (:func:`envs.irsim.irsim_with_lidar`), so that ir-sim scans as the translated world does.

    :param scenario: an ir-sim world file
    :param folder: where the copy goes (a temporary folder)
    :return: the path to hand to the evaluation
    """
    import yaml

    from envs.irsim import irsim_with_lidar, lacks_lidar
    from envs.scenario import load_scenario
    from gbsrl_sb3.dataclass_io import read_yaml_mapping
    from gbsrl_sb3.run.irsim_eval import is_irsim_file

    if not is_irsim_file(scenario):
        return scenario  # the evaluation says what is wrong
    data = read_yaml_mapping(scenario, "--scenario")
    if not lacks_lidar(data):
        return scenario
    lidar = load_scenario(scenario).lidar  # the LiDAR the translation gives them; its one warning says so
    copy = folder / Path(scenario).name
    copy.write_text(yaml.safe_dump(irsim_with_lidar(data, lidar), sort_keys=False))
    warnings.filterwarnings("ignore", message=re.escape(str(copy)))  # the file's warning was given for the original
    return str(copy)


def is_folder(out: str | Path) -> bool:
    """Whether ``gbsrl evaluate -o OUT`` names a folder (which gets the file names the run dir would):
    an existing folder, a path ending in ``/``, or any path that does not end in ``.csv``."""
    return Path(out).is_dir() or str(out).endswith(("/", os.sep)) or Path(out).suffix != ".csv"


def evaluated_config(run_dir: str | Path, screen_overrides: dict | None = None) -> bytes:
    """The ``config.yml`` of what an evaluation played: the run's own, or with ``--screen-set`` the run's
    with those screen keys replaced, so that a folder of ``gbsrl evaluate -o`` never shows an
    overridden screen's figures under the trained screen's config (``gbsrl table`` then also refuses to
    average it with the run's own seeds: their configs differ in more than the seed).

    :param run_dir: the evaluated run dir
    :param screen_overrides: the ``--screen-set`` keys, or None
    """
    from gbsrl_sb3.store.rundir import CONFIG_FILE

    text = (Path(run_dir) / CONFIG_FILE).read_bytes()
    if not screen_overrides:
        return text
    import yaml

    data = yaml.safe_load(text)
    data["screen"] = {**(data.get("screen") or {}), **screen_overrides}
    return yaml.safe_dump(data, sort_keys=False).encode()


def config_beside(run_dir: str | Path, out: str | Path | None, screen_overrides: dict | None = None) -> Path | None:
    """Where the run's ``config.yml`` goes when ``-o`` writes what ``gbsrl table`` reads (``eval.csv``,
    ``eval_<scenario>.csv``, or a folder of them) outside the run dir: beside it, so that
    ``gbsrl table FOLDER`` reads the folder as it reads a run dir (:func:`evaluated_config`: with
    ``--screen-set``, the screen evaluated). Checked before the evaluation.

    :param run_dir: the evaluated run dir
    :param out: the ``-o`` argument (None: the run dir itself)
    :param screen_overrides: the ``--screen-set`` keys, or None
    :return: the ``config.yml`` to write after the evaluation, or None
    :raises FileExistsError: when the folder holds the ``config.yml`` of another run (or of another screen)
    """
    from gbsrl_sb3.store.rundir import CONFIG_FILE, EVAL_FILE

    if out is None:
        return None
    out = Path(out)
    name = Path(EVAL_FILE)
    if is_folder(out):
        folder = out  # a folder of eval_<scenario>.csv
    elif out.name == name.name or out.name.startswith(f"{name.stem}_"):
        folder = out.parent
    else:
        return None  # a file `gbsrl table` does not read
    there = folder / CONFIG_FILE
    if folder.resolve() == Path(run_dir).resolve():
        return None
    if there.is_file() and there.read_bytes() != evaluated_config(run_dir, screen_overrides):
        raise FileExistsError(f"-o/--output {out}: {there} is another run's (or the same run's with another screen); "
                              "one folder per evaluated run and screen, as `gbsrl table` reads them (choose another folder)")
    return there


def _evaluate(args: argparse.Namespace) -> None:
    import tempfile

    from gbsrl_sb3.run.build import check_trained
    from gbsrl_sb3.run.evaluate import default_out, evaluate_run, resolve_checkpoint

    if args.threads is not None:
        if args.threads < 1:
            raise SystemExit(f"gbsrl evaluate: --threads must be >= 1, got {args.threads}")
        from gbsrl_sb3.run.sweep import set_threads

        set_threads(args.threads)
    # a wrong run dir is one line before anything is printed
    checkpoint = checkpoint_arg(args.run_dir, args.checkpoint)
    model_path = resolve_checkpoint(args.run_dir, checkpoint) if checkpoint else None
    check_trained(args.run_dir, model_path)
    overrides = _screen_sets(args.screen_set)
    scenarios = _expand_suite(args.scenario) if args.scenario else [None]
    if len(scenarios) > 1 and args.out and not is_folder(args.out):
        raise SystemExit(f"gbsrl evaluate: -o/--out {args.out}: with several scenarios -o/--out is a folder "
                         "(one eval_<scenario>[_noscreen].csv each)")
    beside = config_beside(args.run_dir, args.out, overrides)
    cells = len(args.n_agents or [0]) * len(args.arrival)
    cell = CellProgress(None if args.log_every < 0 else args.log_every, not args.no_progress and sys.stderr.isatty())
    for scenario in scenarios:
        where = " in ir-sim" if args.sim == "irsim" else ""
        where += f" on {scenario}" if scenario else ""
        print(f"{args.run_dir}: {cells} cell(s) of {args.episodes} trials{where}", flush=True)
        print(f"{'N':>3} {'world':>9} {'arrival':>8} {'success':>8} {'collision':>10} {'timeout':>8} {'steps':>7} "
              f"{'interv.':>8} {'time':>7}", flush=True)
        t0, done = [time.time()], [0]
        cell.start(1, cells)

        def show(r: dict, t0: list = t0, done: list = done) -> None:  # one line per cell as soon as it is done
            cell.clear()
            world = f"{r['width']:.1f}x{r['height']:.1f}"
            print(f"{r['n_agents']:>3} {world:>9} {r['arrival_distance']:>8.2f} {r['success_rate']:>8.0%} "
                  f"{r['collision_rate']:>10.0%} {r['timeout_rate']:>8.0%} {r['avg_steps']:>7.1f} "
                  f"{_pct(r['intervention_rate']):>8} {time.time() - t0[0]:>6.0f}s", flush=True)
            t0[0] = time.time()
            done[0] += 1
            cell.start(done[0] + 1, cells)

        out = args.out
        if out and is_folder(out):
            # a folder: the file the run dir would get, so that screened, unscreened and overridden
            # evaluations of one scenario never overwrite each other there
            out = Path(out) / default_out(Path(), model_path, args.sim, scenario, not args.no_screen, overrides,
                                          args.guide).name
        try:
            with tempfile.TemporaryDirectory(prefix="gbsrl-irsim-") as tmp, warnings.catch_warnings():
                world = irsim_world_for(scenario, Path(tmp)) if args.sim == "irsim" and scenario else scenario
                evaluate_run(args.run_dir, episodes=args.episodes, arrivals=args.arrival, n_agents=args.n_agents,
                             out=out, checkpoint=checkpoint, progress=show, scale_world=args.scale_world, sim=args.sim,
                             scenario=world, trust=args.trust, screen=not args.no_screen, trial_progress=cell,
                             screen_overrides=overrides, zero_shot_rule=args.zero_shot_rule, guide=args.guide)
        except ImportError as err:  # ir-sim, an optional extra
            raise SystemExit(f"gbsrl evaluate: {err}") from None
        finally:
            cell.clear()
    if beside is not None:
        from gbsrl_sb3.atomic import atomic_write

        atomic_write(beside, evaluated_config(args.run_dir, overrides), mode="wb")
        screen = f" with the screen evaluated ({', '.join(f'{k}={v}' for k, v in overrides.items())})" if overrides else ""
        print(f"{beside}: the run's config{screen}, so that `gbsrl table {beside.parent}` reads the folder as a run dir")


def _screen_sets(assignments: list[str]) -> dict[str, Any]:
    """``--screen-set KEY=VALUE`` (repeatable) as a mapping, values parsed as YAML."""
    import yaml

    out = {}
    for text in assignments:
        key, sep, value = text.partition("=")
        if not sep or not key.strip() or "." in key:
            raise ValueError(f"--screen-set {text!r}: expected KEY=VALUE with a key of the screen, e.g. liveness=escape")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _sweep(args: argparse.Namespace) -> None:
    import os

    from gbsrl_sb3.report.tables import build_generalisation, build_tables
    from gbsrl_sb3.run.progress import _clock
    from gbsrl_sb3.run.sweep import FAILED, EvalSpec, SweepSpec, SweepStatus, TaskResult, TaskSpec, parse_seeds, sweep

    scenarios = tuple(_expand_suite(args.scenario or []))
    evaluate = None if args.no_evaluate else EvalSpec(args.episodes, tuple(args.arrival),
                                                      tuple(args.n_agents) if args.n_agents else None, scenarios)

    def tables(runs: list, out_dir: Path) -> dict:  # Tables I / II, and the generalisation matrix when asked
        matrix = build_generalisation(runs, out_dir)
        worlds = _training_worlds(runs)
        beyond = _beyond(runs, out_dir, worlds)
        return {**build_tables(runs, out_dir, varying=_varying(worlds)),
                **{f"generalisation_{k}": v for k, v in matrix.items()}, **{f"beyond_{k}": v for k, v in beyond.items()}}

    out = Path(args.output) if args.output else Path(args.runs_root) / "tables"
    spec = SweepSpec([zoo_config(c) for c in args.configs], parse_seeds(args.seeds), runs_root=Path(args.runs_root),
                     sets=list(args.set), timesteps=args.timesteps, threads_per_task=args.threads_per_task,
                     cpus_per_task=args.cpus_per_task, gpus_per_task=args.gpus_per_task, max_retries=args.max_retries,
                     evaluate=evaluate, tables_out=out)
    total, done = len(spec.configs) * len(spec.seeds), [0]
    where = f"Ray at {args.address}" if args.address else f"a local Ray ({args.num_cpus or os.cpu_count()} CPUs)"
    print(f"sweep: {total} task(s) on {where}; {spec.cpus:g} CPU(s) and {spec.threads_per_task} torch thread(s) "
          "per task", flush=True)

    def show(t: TaskResult) -> None:  # one line per task as soon as it ends
        done[0] += 1
        head = f"[{done[0]}/{total}] {t.name} seed {t.seed}: {t.status}"
        if t.status == FAILED:
            print(f"{head}: {t.error}", flush=True)
            return
        resumed = f" (from {t.resumed_from})" if t.resumed_from else ""
        speed = f", {t.learn_steps_per_s:,.0f} agent-steps/s while learning" if t.learn_steps_per_s else ""
        print(f"{head}, {t.timesteps} timesteps{resumed}{speed}, evaluation {t.evaluation}, {t.wall_s:.0f}s; "
              f"{t.run_dir}", flush=True)

    def started(task: TaskSpec, host: str, attempt: int) -> None:  # one line per task as it starts in a worker
        again = f" (attempt {attempt}: Ray retries it)" if attempt > 1 else ""
        print(f"started {task.cfg.name} seed {task.seed} on {host}{again}", flush=True)

    def status(st: SweepStatus) -> None:  # every --status-every seconds while tasks run
        running = ", ".join(f"{name} ({_clock(s)})" for name, s in st.running) or "none heard of yet"
        failed = f" ({st.failed} failed)" if st.failed else ""
        print(f"sweep {_clock(st.elapsed_s)}: {st.done}/{st.total} done{failed}; running {running}; "
              f"{st.waiting} waiting", flush=True)

    command = "gbsrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        result = sweep(spec, address=args.address, num_cpus=args.num_cpus, log_to_driver=args.worker_logs,
                       progress=show, make_tables=None if evaluate is None else tables, command=command,
                       on_start=started, on_status=status, status_every=args.status_every)
    except KeyboardInterrupt:
        raise SystemExit("gbsrl sweep: interrupted; the runs keep their checkpoints; the same command resumes "
                         "them (finished runs are skipped)") from None
    for path in [*result.tables.values(), result.summary]:
        print(path)
    if result.failed:
        raise SystemExit(f"gbsrl sweep: {len(result.failed)} of {total} task(s) failed (see above and "
                         f"{result.summary}); fix them and run the same command again: finished runs are skipped")
    if result.tables_error:
        raise SystemExit(f"gbsrl sweep: no tables: {result.tables_error}")


def _pct(x: float) -> str:
    """``12.3%``, or ``-`` for nan (no screen)."""
    return "-" if x != x else f"{x:.1%}"


def _list(args: argparse.Namespace) -> None:
    folder = Path(args.zoo)
    files = sorted(folder.glob("*.yml")) + sorted(folder.glob("*.yaml"))
    if not files:
        raise FileNotFoundError(f"--zoo: no *.yml configs in {folder}")
    for path in files:
        about = next((line.lstrip("# ").strip() for line in path.read_text().splitlines() if line.startswith("#")), "")
        shown = path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path
        print(f"{shown!s:<28} {about}")


def _plot(args: argparse.Namespace) -> None:
    from gbsrl_sb3.report.plots import plot_learning_curves

    print(plot_learning_curves(args.run_dirs, args.output, smooth=args.smooth, title=args.title, reps=args.reps))


def _table(args: argparse.Namespace) -> None:
    from gbsrl_sb3.report.tables import build_generalisation, build_tables

    worlds = _training_worlds(args.run_dirs)
    for path in build_tables(args.run_dirs, args.output, reference=args.reference, reps=args.reps,
                             varying=_varying(worlds)).values():
        print(path)
    for path in build_generalisation(args.run_dirs, args.output, reps=args.reps).values():  # runs with --scenario evals
        print(path)
    for path in _beyond(args.run_dirs, args.output, worlds, reps=args.reps).values():  # random beyond n_max
        print(path)


def _training_worlds(run_dirs: list) -> dict:
    """Every run dir's training world, left out where its scenario no longer loads (a moved file):
    the tables read only two facts from it (varying N, n_max)."""
    from gbsrl_sb3.run.evaluate import training_world

    worlds = {}
    for d in run_dirs:
        try:
            worlds[Path(d)] = training_world(d)
        except (FileNotFoundError, ValueError, TypeError):
            continue
    return worlds


def _varying(worlds: dict) -> list:
    """The run dirs trained on varying N (Table I reports them at their smallest evaluated N)."""
    return [d for d, world in worlds.items() if world.n_agents_choices]


def _beyond(run_dirs: list, out_dir: str | Path, worlds: dict, **kwargs: Any) -> dict:
    """Table II beyond the training n_max (:mod:`gbsrl_sb3.report.beyond`) from the runs' ``eval_*_beyond.csv``."""
    from gbsrl_sb3.report.beyond import build_beyond

    return build_beyond(run_dirs, out_dir, {d: world.n_max for d, world in worlds.items()}, **kwargs)


def _render(args: argparse.Namespace) -> None:
    from envs import coop_nav_v0
    from envs.rendering import episode_gif

    if args.run_dir and args.run_dir_opt and args.run_dir != args.run_dir_opt:
        raise ValueError(f"two run dirs given: {args.run_dir} and --run-dir {args.run_dir_opt}; give one")
    run_dir = args.run_dir or args.run_dir_opt
    overrides = {k: v for k, v in (("n_agents", args.n_agents), ("arrival_distance", args.arrival)) if v is not None}
    policy = None
    if run_dir:
        import numpy as np

        from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn
        from gbsrl_sb3.run.evaluate import eval_config

        cfg, model = load_trained(run_dir, trust=args.trust)
        env = make_env_fn(eval_config(cfg, args.scenario), render_mode="rgb_array", **overrides)()
        act = make_controller(model, cfg, env)

        def policy(obs: dict) -> dict:
            actions, intervened = act(np.stack(list(obs.values())))
            env.screen_flags = intervened  # drawn as a red outline
            return dict(zip(obs, actions))
    else:
        env = coop_nav_v0.parallel_env(args.scenario or "random", render_mode="rgb_array", **overrides)
    where = f" on {args.scenario}" if args.scenario and run_dir else ""
    caption = f"policy: {run_dir} (deterministic, with its screen){where}" if run_dir else None
    info = episode_gif(env, args.output, policy=policy, seed=args.seed, max_steps=args.max_steps, every=args.every,
                       strip=args.strip, caption=caption, lidar=args.lidar)
    print(f"{args.output}: {info.get('outcome', 'cut short')} after {info.get('episode_length', args.max_steps)} steps")


def _export(args: argparse.Namespace) -> None:
    from gbsrl_sb3.export.exporter import ExportError, export_run

    try:
        result = export_run(args.run_dir, args.output, checkpoint=checkpoint_arg(args.run_dir, args.checkpoint),
                            opset=args.opset, trust=args.trust)
    except (ExportError, ImportError) as err:
        raise SystemExit(f"gbsrl export: {err}") from None
    print(f"{result.onnx}: the deterministic actor (|ONNX - predict| <= {result.max_error:.2g} on {result.rows_checked} rows)")
    print(f"{result.sidecar}: layout, action map and screen config; load both with "
          "gbsrl_sb3.export.runtime.Controller.load (docs/export.md)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``gbsrl``."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="gbsrl", formatter_class=fmt, allow_abbrev=False,
                                     description="Safe multi-robot RL with Stable-Baselines3: train, tune, evaluate, "
                                                 "sweep, export, plot, table, render, list. Also python -m gbsrl_sb3.",
                                     epilog=f"zoo configs: gbsrl list (in {ZOO})")
    parser.add_argument("--version", action="version", version=f"gbsrl-sb3 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train one zoo config into a run dir", formatter_class=fmt,
                       description="Train one zoo config into a run dir. `gbsrl list` shows the zoo.")
    p.add_argument("config", help="a config file or a zoo config's name, e.g. zoo/ours.yml or ours")
    p.add_argument("--timesteps", type=int, help="override n_timesteps (agent-steps); training stops at the first "
                                                 "rollout boundary at or past it (n_steps x worlds x robots per rollout)")
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--run-dir", help="none = runs/<name>/seed<seed>")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, dotted, value as YAML (e.g. hyperparams.n_steps=64); repeatable")
    p.add_argument("--resume", action="store_true", help="continue the run dir from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar (never shown when not a terminal)")
    p.add_argument("--log-every", type=float, default=30.0, metavar="SECONDS",
                   help="print a training log line this often (0: every rollout, -1: never)")
    p.add_argument("--sb3-log", action="store_true", help="also print SB3's table of logged values")
    p.add_argument("--eval-freq", type=int, metavar="N",
                   help="validate every N timesteps on the validation seeds 700000 + k (never the evaluation's) and "
                        "keep the best model (team success rate, ties by return) as RUN_DIR/best_model.zip, each "
                        "validation in validation.csv; none = no validation")
    p.add_argument("--eval-episodes", type=int, default=20, metavar="K", help="episodes per validation")
    p.add_argument("--tensorboard-log", metavar="DIR", help="also log to TensorBoard under DIR/<name>_seed<seed> "
                                                           "(hyperparams.tensorboard_log; needs pip install tensorboard)")
    p.add_argument("--trust", action="store_true", help=TRUST_HELP)
    p.set_defaults(func=_train)

    p = sub.add_parser("tune", help="tune a zoo config's hyperparameters with Optuna (docs/tuning.md)",
                       formatter_class=fmt,
                       description="Hyperparameter tuning in the RL Zoo way: an Optuna study whose trials train "
                                   "the config with sampled hyperparameters, are evaluated on fixed tuning seeds "
                                   "and pruned when they fall behind. The study lives in a database, so several "
                                   "processes (or machines, with --storage) can add trials to it. See docs/tuning.md.")
    p.add_argument("config", help="a config file or a zoo config's name, e.g. zoo/ours.yml or ours")
    p.add_argument("--trials", type=int, default=10, help="trials this process runs")
    p.add_argument("--timesteps", type=int, help="each trial's budget (agent-steps); none = the config's n_timesteps")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key for every trial, dotted, value as YAML; repeatable")
    p.add_argument("--space", help="search space YAML file; none = the default space of the algorithm (--show-space)")
    p.add_argument("--show-space", action="store_true", help="print the search space in the --space format and exit")
    p.add_argument("--study-name", help="none = the config's name with the --set overrides")
    p.add_argument("--storage", help="Optuna storage: a database URL (sqlite:///f.db, postgresql://...), a .db file or "
                                     "a .log journal file; none = OUT_DIR/<study>.db")
    p.add_argument("-o", "--output", "--out-dir", dest="out_dir", default="runs/tune",
                   help="folder of the default database and of <study>/trial_<k> (--out-dir: its old name)")
    p.add_argument("--eval-freq", type=int, help="timesteps between evaluations (pruning points); none = a fifth of "
                                                 "the budget")
    p.add_argument("--eval-episodes", type=int, default=20, help="tuning episodes per evaluation")
    p.add_argument("--sampler", default="tpe", choices=["tpe", "random"],
                   help="tpe: random for the first --n-startup-trials, then multivariate TPE")
    p.add_argument("--pruner", default="median", choices=["median", "halving", "hyperband", "none"],
                   help="median: stop a trial below the median of the others at the same timestep")
    p.add_argument("--n-startup-trials", type=int, default=5,
                   help="trials sampled at random, and finished before any pruning")
    p.add_argument("--sampler-seed", type=int, help="seed of the sampler (the trials train with the config's seed)")
    p.add_argument("--timeout", type=float, metavar="SECONDS", help="start no trial after this long")
    p.set_defaults(func=_tune)

    p = sub.add_parser("evaluate", help="the evaluation protocol on a run dir: writes eval.csv", formatter_class=fmt,
                       description="The evaluation protocol (docs/evaluation.md) on a run dir: every (N, arrival "
                                   "distance) over the same seeded trials for every method, with the run's screen; "
                                   "one row per cell in eval.csv, one per trial in eval_episodes.csv.")
    p.add_argument("run_dir", help="a run dir written by `gbsrl train`, e.g. runs/ours/seed0")
    p.add_argument("--episodes", type=int, default=100, help="trials per (N, arrival distance)")
    p.add_argument("--arrival", type=float, nargs="+", default=[1.0, 0.8, 0.3], help="arrival distances in metres")
    p.add_argument("--n-agents", type=int, nargs="+", help="robot counts; none given = the training N. Beyond the "
                   "training n_max the policy is rebuilt for more slots (same weights) and the world grows at the "
                   "training density")
    p.add_argument("--scale-world", action=argparse.BooleanOptionalAction, default=None,
                   help="grow the world with N at the training density for every N above the training N "
                        "(default: only above the training n_max)")
    p.add_argument("-o", "--output", "--out", dest="out",
                   help="output CSV, or a folder (a path not ending in .csv; always with several --scenario) that "
                        "gets the names the run dir would; --out: its old name. None = RUN_DIR/eval.csv "
                        "(eval_<checkpoint>.csv for a checkpoint, _irsim, _<scenario>, _noscreen and "
                        "_screen-<key>-<value> added with --sim irsim, --scenario, --no-screen and --screen-set). "
                        "DIR/eval.csv or DIR/eval_<scenario>.csv elsewhere also gets the run's config.yml (with "
                        "--screen-set, the screen evaluated), so that `gbsrl table DIR` reads DIR as a run dir")
    p.add_argument("--checkpoint", help="evaluate a checkpoint instead of the final model: a timestep count "
                                        "(e.g. 400000), best (best_model.zip, kept by train --eval-freq) or a model "
                                        "file; the output is then eval_<model>.csv")
    p.add_argument("--no-progress", action="store_true",
                   help="hide the trials-done line within a cell (shown on stderr only when it is a terminal)")
    p.add_argument("--log-every", type=float, default=30.0, metavar="SECONDS",
                   help="when stderr is not a terminal (a log), a trials-done line within a cell this often "
                        "(-1: never; built-in env)")
    p.add_argument("--sim", choices=["builtin", "irsim"], default="builtin",
                   help="builtin: this package's env; irsim: ir-sim 2.12 drives the robots with the run's policy and "
                        "screen (needs --scenario, an ir-sim world file, and pip install -e .[irsim]; docs/irsim.md)")
    p.add_argument("--scenario", nargs="+",
                   help="evaluate on these scenarios instead of the run's own, one eval_<scenario>.csv each: names or "
                        "YAML files, ir-sim worlds included (their random groups drawn with each trial's seed, as "
                        "ir-sim draws them); `suite` = the scenarios of envs/scenarios/suite.yaml; each at its own "
                        "N (its file's n_agents) unless --n-agents is given. `gbsrl table` turns them into the "
                        "generalisation matrix")
    p.add_argument("--no-screen", action="store_true",
                   help="evaluate the policy alone, without the run's screen: the safety it has learned (writes "
                        "eval_noscreen.csv, eval_<scenario>_noscreen.csv)")
    p.add_argument("--zero-shot-rule", choices=["density", "task", "task_world"], default="density",
                   help="how a world grows with N beyond the training n_max: density (sides by sqrt(N / N_train), "
                        "obstacles by N / N_train), task (also every robot's training trip, the time limit of the "
                        "longest trip, the rows of the K = n_max - 1 nearest robots: any actor acts at any N) or "
                        "task_world (task, the time limit grown with the world's side); docs/evaluation.md")
    p.add_argument("--screen-set", action="append", default=[], metavar="KEY=VALUE",
                   help="replace a key of the run's screen at evaluation (gbsrl_sb3.safety.cblf.CBLFConfig, value as "
                        "YAML), e.g. liveness=escape: deploy with another screen than the one trained with; repeatable "
                        "(writes eval_screen-<key>-<value>.csv, eval_<scenario>_screen-<key>-<value>.csv)")
    p.add_argument("--guide", choices=["none", "map"], default="none",
                   help="map: where the static obstacles hide a robot's goal, its row holds a waypoint of its shortest "
                        "path on the map instead (a deployment option beyond the paper; the reward and arrival keep "
                        "the goal; docs/evaluation.md); writes eval_guide-map.csv, eval_<scenario>_guide-map.csv")
    p.add_argument("--threads", type=int, metavar="N",
                   help="torch (OpenMP / MKL) threads; none = torch's default. The trials step a few robots at a "
                        "time, so 1 loses nothing and keeps a second core for a training beside it; the trials are "
                        "the same with any count")
    p.add_argument("--trust", action="store_true", help=TRUST_HELP)
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("sweep", help="train, evaluate and table configs x seeds as Ray tasks (docs/sweeps.md)",
                       formatter_class=fmt,
                       description="Every (config, seed) as one Ray task: trained into RUNS_ROOT/<name>/seed<seed> "
                                   "(as `gbsrl train` names it), evaluated with the evaluation protocol, then the "
                                   "tables of all of them. Run it again to resume: finished runs are skipped, "
                                   "killed ones continue from their checkpoints. See docs/sweeps.md.")
    p.add_argument("configs", nargs="+", help="config files or zoo names, e.g. zoo/ours.yml mappo")
    p.add_argument("--seeds", default="0", help="seeds: 0-4 (both ends), 0,2,5 or 3")
    p.add_argument("--address", help="a Ray cluster: ray://head:10001, head:6379 or auto (gives up after 30 s when "
                                     "nothing answers); none = start a local Ray on this machine (shut down at the end)")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray; none = this machine's cores")
    p.add_argument("--runs-root", default="runs", help="folder of the run dirs (on a cluster: shared by every node)")
    p.add_argument("--timesteps", type=int, help="override n_timesteps (agent-steps) of every config; each run stops at "
                                                 "the first rollout boundary at or past it")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of every config, dotted, value as YAML (enters the run names); repeatable")
    p.add_argument("--threads-per-task", type=int, default=1,
                   help="torch threads of each task (1 measured best on 2 cores: results/sweep_threads.md)")
    p.add_argument("--cpus-per-task", type=float, help="Ray CPUs each task reserves; none = --threads-per-task")
    p.add_argument("--gpus-per-task", type=float, default=0.0, help="Ray GPUs each task reserves (device: cuda)")
    p.add_argument("--max-retries", type=int, default=2,
                   help="Ray retries of a task that raised or whose worker died; a retry resumes from the checkpoint")
    p.add_argument("--episodes", type=int, default=100, help="evaluation trials per (N, arrival distance)")
    p.add_argument("--arrival", type=float, nargs="+", default=[1.0, 0.8, 0.3], help="arrival distances in metres")
    p.add_argument("--n-agents", type=int, nargs="+", help="evaluation robot counts; none = each run's training N")
    p.add_argument("--scenario", nargs="+", help="also evaluate every run on these scenarios (`suite` = the "
                   "scenarios of envs/scenarios/suite.yaml), each at its own N, for the generalisation matrix")
    p.add_argument("--no-evaluate", action="store_true", help="train only (no evaluation, no tables)")
    p.add_argument("-o", "--output", help="folder of the tables and sweep.csv; none = RUNS_ROOT/tables")
    p.add_argument("--worker-logs", action="store_true",
                   help="print the tasks' training log lines here (they are in Ray's session logs anyway)")
    p.add_argument("--status-every", type=float, default=60.0, metavar="SECONDS",
                   help="print a status line (done, running, waiting) this often; a line per task is printed as it "
                        "starts and as it ends in any case")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("export", help="write a run's deterministic controller as ONNX + its screen (docs/export.md)",
                       formatter_class=fmt,
                       description="Write the run's deterministic actor as ONNX (rows [batch, obs_dim] -> the action "
                                   "model.predict(rows, deterministic=True) returns, any N <= n_max) and beside it "
                                   "OUTPUT.json: layout, action map and the screen's config. "
                                   "gbsrl_sb3.export.runtime runs both without torch or SB3. See docs/export.md.")
    p.add_argument("run_dir", help="a run dir written by `gbsrl train`, e.g. results/runs/ours/seed0")
    p.add_argument("-o", "--output", required=True, help="the .onnx file (OUTPUT.json is written beside it)")
    p.add_argument("--checkpoint", help="export a checkpoint instead of the final model: a timestep count "
                                        "(e.g. 400000), best (best_model.zip, train --eval-freq) or a model file")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset")
    p.add_argument("--trust", action="store_true", help=TRUST_HELP)
    p.set_defaults(func=_export)

    p = sub.add_parser("list", help="the zoo configs, with the first line of each one's header", formatter_class=fmt)
    p.add_argument("--zoo", default=str(ZOO), help="folder of configs")
    p.set_defaults(func=_list)

    p = sub.add_parser("plot", help="learning curves of run dirs, one line per config", formatter_class=fmt)
    p.add_argument("run_dirs", nargs="+", help="run dirs written by `gbsrl train`; runs of one config name are "
                                               "its seeds (mean and 95%% band)")
    p.add_argument("-o", "--output", required=True,
                   help="image file (panels: return, success, collision and screen intervention rates)")
    p.add_argument("--smooth", type=int, default=20, help="rolling mean over this many world episodes")
    p.add_argument("--title", help="the figure's title; none = no title")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples of the 95%% band over seeds (rliable)")
    p.set_defaults(func=_plot)

    p = sub.add_parser("table", help="the paper's tables I and II from evaluated run dirs", formatter_class=fmt)
    p.add_argument("run_dirs", nargs="+", help="run dirs with an eval.csv (`gbsrl evaluate` writes it into the run "
                                               "dir), or folders `gbsrl evaluate RUN -o DIR/eval.csv` wrote (with "
                                               "the run's config.yml); runs of one config name are its seeds")
    p.add_argument("-o", "--output", required=True,
                   help="folder for table1.csv, table2.csv, improvement.csv and tables.md")
    p.add_argument("--reference", default="ours",
                   help="config whose probability of improvement over every other config is reported")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples per 95%% interval (rliable)")
    p.set_defaults(func=_table)

    p = sub.add_parser("render", help="write a GIF of one episode", formatter_class=fmt)
    p.add_argument("run_dir", nargs="?", help="a run dir written by `gbsrl train`: play its final policy with its "
                                             "screen; none = random actions")
    p.add_argument("--run-dir", dest="run_dir_opt", metavar="RUN_DIR", help="the same as the positional RUN_DIR")
    p.add_argument("--scenario", help="scenario name or YAML file; none = the run's own (random without a run)")
    p.add_argument("--n-agents", type=int, help="robots in the world; none = the scenario's")
    p.add_argument("--arrival", type=float, help="arrival distance in metres; none = the scenario's")
    p.add_argument("--seed", type=int, default=0, help="reset seed of the episode (the evaluation's trial k is "
                                                       "1000000 + k)")
    p.add_argument("--max-steps", type=int, help="cut the episode after this many steps; none = until it ends")
    p.add_argument("--every", type=int, default=2, help="keep one frame in this many")
    p.add_argument("--strip", help="also write a PNG strip of 5 frames of the episode")
    p.add_argument("--lidar", default="hits", choices=["hits", "rays", "none"],
                   help="draw the LiDAR as hit points, full rays (GIFs of moving robots about 5x larger) or not at all")
    p.add_argument("-o", "--output", required=True, help="GIF file")
    p.add_argument("--trust", action="store_true", help=TRUST_HELP)
    p.set_defaults(func=_render)
    for command in sub.choices.values():
        command.allow_abbrev = False  # --episode is not --episodes
    parser.commands = sub.choices  # for the subcommand's own usage line on an unknown argument
    return parser


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``gbsrl`` console script."""
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the subcommand's usage, not the top level's
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        args.func(args)
    except (ValueError, TypeError, OSError) as err:  # bad input, a missing or unwritable file, a full disk
        raise SystemExit(f"gbsrl {args.command}: {err}") from None


if __name__ == "__main__":
    main()
