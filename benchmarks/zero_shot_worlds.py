"""Scenario files of the zero-shot protocol's grown worlds, for ``gbsrl evaluate --scenario FILE``.

Run: ``.venv/bin/python benchmarks/zero_shot_worlds.py [--n 16 64 256 1024] [--rule task]
[--scenario random] [-o results/zero_shot/worlds]``.

Each file is the training scenario (``envs/scenarios/<scenario>.yaml``) with the overrides of
``gbsrl_sb3.run.scale.grown_world(train, N, rule)`` applied: the rule's values are the file's own
keys (``n_agents``, ``width`` / ``height``, the obstacle counts, ``random.tile``, ``t_max``,
``max_neighbours``, ``position_scale``), so ``gbsrl evaluate RUN --scenario FILE`` plays the
protocol's trials on it with the run's own model and screen, and every row of its CSV names the
file (``scenario`` column) and the world's size. ``gbsrl evaluate --n-agents N`` grows worlds with
the ``density`` rule only; these files are how the ``task`` rule reaches the command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from envs.scenario import SCENARIO_DIR, load_scenario
from gbsrl_sb3.dataclass_io import merge, read_yaml_mapping
from gbsrl_sb3.run.scale import RULES, grown_world


def world_file(scenario: str, n: int, rule: str, out_dir: Path) -> Path:
    """Write the grown world of ``n`` robots and check that it loads.

    :param scenario: a shipped scenario name (``random`` or ``swap``)
    :param n: robots
    :param rule: one of :data:`gbsrl_sb3.run.scale.RULES`
    :param out_dir: where to write ``<scenario>_<rule>_n<N>.yaml``
    :return: the file
    """
    train = load_scenario(scenario)
    data = merge(read_yaml_mapping(SCENARIO_DIR / f"{scenario}.yaml", "scenario file"), grown_world(train, n, rule=rule))
    data["name"] = f"{scenario}_{rule}_n{n}"
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{data['name']}.yaml"
    header = (f"# {n} robots grown from envs/scenarios/{scenario}.yaml by gbsrl_sb3.run.scale.grown_world(rule={rule!r});\n"
              "# written by benchmarks/zero_shot_worlds.py (docs/evaluation.md, 'Zero-shot to many robots')\n")
    path.write_text(header + yaml.safe_dump(data, sort_keys=False))
    load_scenario(path)  # the file is a valid scenario
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, nargs="+", default=[16, 64, 256, 1024], help="robot counts")
    parser.add_argument("--rule", default="task", choices=RULES)
    parser.add_argument("--scenario", default="random", help="the training scenario to grow")
    parser.add_argument("-o", "--out", type=Path, default=Path("results/zero_shot/worlds"))
    args = parser.parse_args()
    for n in args.n:
        print(world_file(args.scenario, n, args.rule, args.out))


if __name__ == "__main__":
    main()
