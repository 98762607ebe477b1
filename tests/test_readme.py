"""The README's Python blocks run as pasted, each on its own, in a fresh interpreter."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_python_blocks():
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_readme_block_runs(k, tmp_path):
    code = BLOCKS[k]
    # blocks read the shipped results by their path in the repository and write into the cwd
    code = code.replace('"results/', f'"{ROOT}/results/')
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "2"})
    assert res.returncode == 0, f"README block {k}:\n{code}\n{res.stderr[-3000:]}"


# --- the command block after `make train` runs as written ------------------------------------------
def cli_block() -> list[list[str]]:
    """The gbsrl commands of the README's block under 'Training, evaluation, plots, tables', as argv lists."""
    import shlex

    section = (ROOT / "README.md").read_text().split("### Training, evaluation, plots, tables", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, flags=re.S).group(1)
    return [shlex.split(line, comments=True) for line in block.splitlines() if line.strip()]


def make_train_run() -> Path:
    """The run dir `make train` leaves: the Makefile's CONFIG trained as `gbsrl train` names it."""
    import yaml

    config = re.search(r"^CONFIG \?= (\S+)$", (ROOT / "Makefile").read_text(), flags=re.M).group(1)
    cfg = yaml.safe_load((ROOT / config).read_text())
    return Path("runs") / cfg["name"] / f"seed{cfg['seed']}"


def test_the_cli_block_after_make_train_runs_as_written():
    """Every line parses, and names only files the repository ships, `make train` trains or an earlier line writes."""
    import yaml

    from envs.scenario import scenario_names
    from gbsrl_sb3 import cli
    from gbsrl_sb3.run.evaluate import default_out

    parser = cli.build_parser()
    made = {make_train_run(): {"eval": False, "best": False, "config": ROOT / "zoo" / "ours.yml"}}

    def run_dir(path: str) -> dict:
        if Path(path) in made:
            return made[Path(path)]
        assert (ROOT / path / "config.yml").is_file(), f"{path}: neither shipped nor made by an earlier line"
        return {"eval": (ROOT / path / "eval.csv").is_file(), "best": False, "config": ROOT / path / "config.yml"}

    lines = cli_block()
    assert lines and all(argv[0] == "gbsrl" for argv in lines)
    for argv in lines:
        args = parser.parse_args(argv[1:])  # exits on an unknown or misspelt option
        if args.command == "train":
            cfg = yaml.safe_load(cli.zoo_config(args.config).read_text())
            made[Path("runs") / cfg["name"] / f"seed{args.seed if args.seed is not None else cfg['seed']}"] = {
                "eval": False, "best": args.eval_freq is not None, "config": cli.zoo_config(args.config)}
        elif args.command == "evaluate":
            run = run_dir(args.run_dir)
            for scenario in args.scenario or []:
                assert scenario in [*scenario_names(), "suite"] or (ROOT / scenario).is_file(), scenario
            if args.checkpoint == "best":
                assert run["best"], f"{args.run_dir}: no line trains it with --eval-freq"
            elif args.checkpoint:
                cfg = yaml.safe_load(run["config"].read_text())
                step = int(args.checkpoint)
                assert step % cfg["checkpoint_freq"] == 0 and step <= cfg["n_timesteps"], args.checkpoint
            out = Path(args.out) if args.out else default_out(Path(args.run_dir), None, args.sim, None)
            if out.name == "eval.csv" and not args.checkpoint and not args.scenario and args.sim == "builtin":
                target = out.parent if args.out else Path(args.run_dir)
                made[target] = {**run, "eval": True}
        elif args.command in ("plot", "table", "export"):
            for path in getattr(args, "run_dirs", None) or [args.run_dir]:
                run = run_dir(path)
                if args.command == "table":
                    assert run["eval"], f"{path}: no eval.csv for `gbsrl table` (no earlier line writes one)"
        elif args.command == "sweep":
            assert all(cli.zoo_config(c).is_file() for c in args.configs)
