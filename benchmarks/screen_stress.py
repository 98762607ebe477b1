"""Stress test of the CBLF screen: random and adversarial policies on every suite scenario,
with and without LiDAR noise; counts collisions and the smallest separations seen.

Run: ``.venv/bin/python benchmarks/screen_stress.py [--episodes 20] [--minutes M] [--worlds 16]
[--noise 0 0.05] [--seed 0] [-o stress.csv]``. Exit status 1 if any robot collided.

Every *cell* is one (scenario, policy, noise) triple:

- scenarios: the components of the suite (``envs/scenarios/suite.yaml``, read from the file, or
  ``--suite``), each built from its own scenario file, as shipped (``circle`` and ``dense`` with
  8 robots; ``--n-agents`` sets one count for all; ``--as-suite`` builds them as the suite does,
  :func:`envs.scenario.mixture_components`: 4 robots each);
- noise: Gaussian range noise of the given std in metres on every LiDAR return that hits
  something (``lidar.range_std``, the env's own noise, :class:`envs.spec.LidarSpec`), 0 = exact;
  the screen reads the noisy scan from the observation, as in training, and assumes it exact;
- policies (each reads the observation row alone; the adversarial ones never slow down):

  * ``random``: uniform actions in the action space ``[-1, 1]^2``;
  * ``toward``: full speed, turning as fast as it can toward the nearest thing it knows of: the
    nearest other robot (from the relative poses ``E_ij`` of the row, also behind the robot,
    where the LiDAR is blind) or the nearest LiDAR return, whichever is closer. Every robot
    pursues its neighbours and drives into walls: the screen's worst case, every step asks for
    a collision course (in open worlds the nearest thing is mostly a wall);
  * ``chase``: full speed at the nearest other robot alone (``E_ij``), walls and obstacles
    ignored: every robot pursues another that pursues a third, so the screen faces obstacles
    that move at full speed toward it (the screen's ``obstacle_speed`` margin);
  * ``goal``: full speed straight at the robot's goal (the row's goal bearing), turning as fast
    as it can, no avoidance: in ``swap`` and ``circle`` every path crosses the centre at once,
    in ``corridor`` both sides meet in the gap; robots arrive and park in the others' paths;
  * ``spin-dash``: full speed always, alternating blocks of a full turn (``w = +-w_max``, a
    tight circle, side drawn per block) and a straight dash (``w = 0``), block lengths drawn in
    3 .. 12 steps: the robot keeps swinging its heading into what its 180-degree LiDAR has not
    seen and then dashes.

  ``toward``, ``chase`` and ``goal`` add uniform noise of ``--turn-noise`` (default 0.1) x
  ``w_max`` to their turn rate: ``swap``, ``circle`` and ``sudden_stop`` draw little more than a
  rotation of the whole formation, so deterministic policies would replay one episode.

The screen is the one of ``--config`` (default ``zoo/ours.yml``: ``CBLFConfig.from_env(world,
**config.screen)``, :func:`gbsrl_sb3.run.build.screen_config`), on the batched vector env of
:func:`gbsrl_sb3.vec_env.make_vec_env` behind :class:`~gbsrl_sb3.safety.wrappers.CBLFVecEnvWrapper`,
as training runs it. ``--no-screen`` leaves it out (to see that the policies do collide).

Budget: every cell runs ``--worlds`` worlds as one batch until ``--episodes`` episodes have ended
in it, or until its share (``--minutes`` / number of cells) of the time budget is spent, whichever
comes first. ``episodes`` counts the episodes that ended; ``robot-steps`` counts every robot-step
taken, the unfinished episodes' too (a collision ends its episode, so it is always counted).

Columns: ``coll_eps`` episodes that ended in a collision; ``rr`` robot-robot contacts (pairs),
``ro`` robot-obstacle contacts, ``rw`` robot-wall contacts (the world's border; a corridor's walls
are obstacles), read from the env's ``info["collided_with"]``; ``min_rr`` the smallest centre
distance between two robots after any step (contact below 2 x radius); ``min_ro`` the smallest
distance from a robot's centre to an obstacle or wall after any step (contact below the radius);
``interv`` the share of the moving robots' steps whose action the screen replaced
(:func:`gbsrl_sb3.run.monitor.count_interventions`); ``unverified`` the moving robots' steps on which
the screen found no verified action (``cblf_h < 0``: even its fallback stop was not verified);
``success`` / ``timeout`` the other outcomes; ``wiring`` whether the wrapper's
:class:`~gbsrl_sb3.safety.cblf.CBLFWiringWarning` fired (a collision after a verified action).
The distances are measured on the engine's state right after each step, before the vector env
resets the worlds that ended (:class:`Distances` wraps the batch's ``step``), with
:func:`envs.geometry.point_segment_distance` on the world's segments and the centre distance to
its round obstacles minus their radius.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from envs import coop_nav_v0
from envs.engine import position_scale
from envs.geometry import point_segment_distance
from envs.scenario import ScenarioConfig, load_scenario, mixture_components
from gbsrl_sb3.algos.active import can_act_next
from gbsrl_sb3.infos import info_flags
from gbsrl_sb3.run.build import screen_config
from gbsrl_sb3.run.config import TrainConfig, load_config
from gbsrl_sb3.run.monitor import count_interventions
from gbsrl_sb3.safety import cblf_jit
from gbsrl_sb3.safety.cblf import CBLFWiringWarning
from gbsrl_sb3.vec_env import make_vec_env

ROOT = Path(__file__).resolve().parent.parent
SEED_STRIDE = 100_000
"""Cell c seeds its worlds ``seed + SEED_STRIDE * c + k`` and its policy ``seed + SEED_STRIDE * c``."""
POLICIES = ("random", "toward", "chase", "goal", "spin-dash")
COLUMNS = ("scenario", "policy", "noise_std", "robots", "episodes", "robot_steps", "coll_eps", "rr", "ro", "rw",
           "min_rr", "min_ro", "interventions", "moving_steps", "interv", "unverified", "success", "timeout",
           "wiring", "seconds")
"""The CSV's columns (``-o``), one row per cell and a last row ``total``."""


# --- policies ------------------------------------------------------------------------------
class Policy:
    """``act(obs [R, D]) -> actions [R, 2]`` in ``[-1, 1]`` for the rows of one cell's vector env.

    :param world: one world of the cell (its layout, robot, LiDAR, dt and scenario)
    :param rows: rows of the vector env
    :param rng: the cell's generator
    """

    def __init__(self, world: Any, rows: int, rng: np.random.Generator) -> None:
        self.layout, self.robot, self.lidar, self.dt = world.layout, world.robot, world.lidar, world.dt
        self.pos_scale = position_scale(world.config)  # metres per unit of E_ij (one scenario per cell)
        self.rows, self.rng = rows, rng

    turn_noise = 0.0
    """Uniform noise on the turn rate of :meth:`full_speed_toward`, as a fraction of ``w_max``."""

    def full_speed_toward(self, bearing: np.ndarray) -> np.ndarray:
        """Full speed, turning toward ``bearing`` (radians, robot frame) as fast as the robot can
        (plus :attr:`turn_noise`)."""
        r = self.robot
        w = bearing / self.dt
        if self.turn_noise:
            w = w + self.rng.uniform(-self.turn_noise, self.turn_noise, w.shape) * r.w_max
        return r.from_unicycle(np.full_like(w, r.v_max), np.clip(w, r.w_min, r.w_max))

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class RandomPolicy(Policy):
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (self.rows, 2)).astype(np.float32)


class TowardPolicy(Policy):
    def act(self, obs: np.ndarray) -> np.ndarray:
        parts = self.layout.split(obs)
        scan = parts.nodes[:, 0, self.layout.lidar_slice].astype(np.float64) * self.lidar.r_max  # [R, B] metres
        beam = scan.argmin(axis=-1)
        d_scan = scan[np.arange(self.rows), beam]
        b_scan = self.lidar.angles[beam]
        rel = parts.poses[:, 1:, :2].astype(np.float64) * self.pos_scale  # [R, n_max - 1, 2] others, ego frame
        d_rob = np.where(parts.present[:, 1:] > 0, np.hypot(rel[..., 0], rel[..., 1]), np.inf)
        j = d_rob.argmin(axis=-1)
        near = rel[np.arange(self.rows), j]
        b_rob = np.arctan2(near[:, 1], near[:, 0])
        robot_first = d_rob[np.arange(self.rows), j] < np.where(d_scan < self.lidar.r_max, d_scan, np.inf)
        return self.full_speed_toward(np.where(robot_first, b_rob, b_scan))


class ChasePolicy(Policy):
    def act(self, obs: np.ndarray) -> np.ndarray:
        parts = self.layout.split(obs)
        rel = parts.poses[:, 1:, :2].astype(np.float64)  # [R, n_max - 1, 2] the others in the ego's frame
        d = np.where(parts.present[:, 1:] > 0, np.hypot(rel[..., 0], rel[..., 1]), np.inf)
        near = rel[np.arange(self.rows), d.argmin(axis=-1)]
        return self.full_speed_toward(np.arctan2(near[:, 1], near[:, 0]))


class GoalPolicy(Policy):
    def act(self, obs: np.ndarray) -> np.ndarray:
        goal = self.layout.split(obs).nodes[:, 0, self.layout.goal_slice].astype(np.float64)  # dx, dy, bearing / pi
        return self.full_speed_toward(goal[:, 2] * np.pi)


class SpinDashPolicy(Policy):
    def __init__(self, world: Any, rows: int, rng: np.random.Generator) -> None:
        super().__init__(world, rows, rng)
        self.left = rng.integers(3, 13, rows)  # steps left in the current block
        self.spinning = rng.random(rows) < 0.5
        self.side = rng.choice([-1.0, 1.0], rows)

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.left -= 1
        new = self.left <= 0
        if new.any():
            k = int(new.sum())
            self.spinning[new] = ~self.spinning[new]
            self.side[new] = self.rng.choice([-1.0, 1.0], k)
            self.left[new] = self.rng.integers(3, 13, k)
        r = self.robot
        w = np.where(self.spinning, np.where(self.side > 0, r.w_max, r.w_min), 0.0)
        return r.from_unicycle(np.full(self.rows, r.v_max), w)


POLICY_CLASSES: dict[str, type[Policy]] = {"random": RandomPolicy, "toward": TowardPolicy, "chase": ChasePolicy,
                                           "goal": GoalPolicy,
                                           "spin-dash": SpinDashPolicy}


# --- measurement ---------------------------------------------------------------------------
@dataclass
class Tally:
    """What one cell (or the total) saw."""

    robots: int = 0
    screened: bool = False
    episodes: int = 0
    robot_steps: int = 0
    coll_eps: int = 0
    rr: int = 0
    ro: int = 0
    rw: int = 0
    min_rr: float = float("inf")
    min_ro: float = float("inf")
    interventions: int = 0
    moving_steps: int = 0
    unverified: int = 0
    success: int = 0
    timeout: int = 0
    wiring: bool = False
    seconds: float = 0.0

    @property
    def interv(self) -> float:
        return self.interventions / self.moving_steps if self.moving_steps else float("nan")

    def add(self, other: Tally) -> None:
        for name in ("episodes", "robot_steps", "coll_eps", "rr", "ro", "rw", "interventions", "moving_steps",
                     "unverified", "success", "timeout"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.min_rr, self.min_ro = min(self.min_rr, other.min_rr), min(self.min_ro, other.min_ro)
        self.wiring |= other.wiring
        self.screened |= other.screened
        self.seconds += other.seconds


class Distances:
    """The smallest robot-robot centre distance and robot-to-shape distance of a batch of worlds,
    measured right after every engine step (before the vector env resets the worlds that ended).

    :param batch: the vector env's :class:`envs.engine.WorldBatch`; its ``step`` is wrapped
    """

    def __init__(self, batch: Any) -> None:
        self.batch = batch
        self.min_rr = self.min_ro = float("inf")
        self._pairs = np.triu_indices(batch.n_agents, 1)
        inner = batch.step

        def step(actions: np.ndarray) -> tuple:
            out = inner(actions)
            self.measure()
            return out

        batch.step = step

    def measure(self) -> None:
        b = self.batch
        if b.n_agents > 1:
            self.min_rr = min(self.min_rr, float(b.dists[:, self._pairs[0], self._pairs[1]].min()))
        pos = b.pose[..., :2]  # [W, N, 2]
        d = point_segment_distance(pos, b.segments).min()  # walls and polygons (padding lies far away)
        ob = b.obstacles  # [W, C, 3] round obstacles
        d_circ = np.hypot(pos[..., :, None, 0] - ob[:, None, :, 0], pos[..., :, None, 1] - ob[:, None, :, 1]) \
            - ob[:, None, :, 2]
        self.min_ro = min(self.min_ro, float(d), float(d_circ.min()))


def count_contacts(infos: list[dict], n: int, tally: Tally) -> None:
    """Add the step's contacts (``info["collided_with"]`` of every robot) to ``tally``: a robot
    pair once (by its lower-numbered robot), a shape once per robot touching it."""
    for row, info in enumerate(infos):
        if not info.get("collided"):
            continue
        for name in filter(None, (s.strip() for s in str(info.get("collided_with", "")).split(","))):
            if name.startswith("robot_"):
                tally.rr += int(name[len("robot_"):]) > row % n
            elif name == "wall":
                tally.rw += 1
            else:
                tally.ro += 1


def scenarios(suite: str, n_agents: int | None, as_suite: bool, noise: float,
              names: list[str] | None) -> list[ScenarioConfig]:
    """The suite's components (in the suite's order), with LiDAR range noise ``noise``."""
    mix = load_scenario(suite)
    if mix.layout != "mixture":
        raise SystemExit(f"--suite {suite}: not a mixture (layout: {mix.layout})")
    lidar = {"range_std": float(noise)}
    extra = {} if n_agents is None else {"n_agents": n_agents}
    if as_suite:
        comps = mixture_components(load_scenario(suite, lidar=lidar, **extra))
    else:
        comps = [load_scenario(item.scenario, lidar=lidar, **extra) for item in mix.mixture]
    if names:
        unknown = sorted(set(names) - {c.name for c in comps})
        if unknown:
            raise SystemExit(f"--scenarios: {unknown} not in the suite ({[c.name for c in comps]})")
        comps = [c for c in comps if c.name in names]
    return comps


def run_cell(scenario: ScenarioConfig, policy: str, screen: TrainConfig | None, worlds: int, episodes: int,
             seconds: float, seed: int, turn_noise: float = 0.0) -> Tally:
    """One cell: ``worlds`` worlds of ``scenario`` under ``policy`` until ``episodes`` episodes ended
    or ``seconds`` passed.

    :param screen: the config whose screen is put in front (None: no screen)
    """
    base = make_vec_env(lambda: coop_nav_v0.parallel_env(scenario), worlds, seed=seed)
    world = base.world
    n = scenario.n_agents
    dist = Distances(base.venv.batch)
    venv = base
    if screen is not None:
        from gbsrl_sb3.safety.wrappers import CBLFVecEnvWrapper

        with warnings.catch_warnings():  # from_specs warns that noisy ranges are read as exact: known here
            warnings.simplefilter("ignore", CBLFWiringWarning)
            config = screen_config(screen, world)
        venv = CBLFVecEnvWrapper(base, config)
    tally = Tally(robots=n, screened=screen is not None)
    pol = POLICY_CLASSES[policy](world, venv.num_envs, np.random.default_rng(seed))
    pol.turn_noise = turn_noise
    obs = venv.reset()
    arrived = np.zeros(venv.num_envs, dtype=bool)  # arrived before the step
    shape = (worlds, n)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CBLFWiringWarning)
        while tally.episodes < episodes and time.perf_counter() - t0 < seconds:
            obs, _, dones, infos = venv.step(pol.act(obs))
            tally.robot_steps += venv.num_envs
            moving = ~arrived
            if screen is not None:
                hit = info_flags(infos, "cblf_intervened")
                h = np.fromiter((info["cblf_h"] for info in infos), dtype=float, count=venv.num_envs)
                iv, mv = count_interventions(hit.reshape(shape), arrived.reshape(shape))
                tally.interventions += int(iv.sum())
                tally.moving_steps += int(mv.sum())
                tally.unverified += int(((h < 0) & moving).sum())
            else:
                tally.moving_steps += int(moving.sum())
            count_contacts(infos, n, tally)
            for k in np.flatnonzero(dones[::n]):
                outcome = infos[k * n].get("outcome", "")
                tally.episodes += 1
                tally.coll_eps += outcome == "collision"
                tally.success += outcome == "success"
                tally.timeout += outcome == "timeout"
            arrived = ~can_act_next(info_flags(infos, "arrived"), dones)
    tally.seconds = time.perf_counter() - t0
    tally.wiring = any(issubclass(w.category, CBLFWiringWarning) for w in caught)
    tally.min_rr, tally.min_ro = dist.min_rr, dist.min_ro
    venv.close()
    return tally


# --- output --------------------------------------------------------------------------------
def _m(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.3f}"


def row_of(scenario: str, policy: str, noise: float | str, t: Tally) -> dict[str, Any]:
    """A CSV row (distances and the rate to 6 decimals; "" where there is none)."""
    def num(x: float, ok: bool = True) -> float | str:
        return round(x, 6) if ok and np.isfinite(x) else ""

    return {"scenario": scenario, "policy": policy, "noise_std": noise, "robots": t.robots or "", "episodes": t.episodes,
            "robot_steps": t.robot_steps, "coll_eps": t.coll_eps, "rr": t.rr, "ro": t.ro, "rw": t.rw,
            "min_rr": num(t.min_rr), "min_ro": num(t.min_ro), "interventions": t.interventions,
            "moving_steps": t.moving_steps, "interv": num(t.interv, t.screened), "unverified": t.unverified,
            "success": t.success, "timeout": t.timeout, "wiring": int(t.wiring), "seconds": round(t.seconds, 1)}


HEADER = (f"{'scenario':<12} {'policy':<10} {'noise':>5} {'N':>2} {'episodes':>8} {'robot-steps':>12} {'coll_eps':>8} "
          f"{'rr':>4} {'ro':>4} {'rw':>4} {'min_rr':>7} {'min_ro':>7} {'interv':>7} {'unverified':>10} {'success':>7} "
          f"{'timeout':>7} {'wiring':>6} {'s':>6}")


def line_of(scenario: str, policy: str, noise: float | str, t: Tally) -> str:
    """A line of the printed table (the same figures as :func:`row_of`, rounded once, from the tally)."""
    interv = f"{t.interv:.1%}" if t.screened and np.isfinite(t.interv) else "-"
    unver = str(t.unverified) if t.screened else "-"
    noise = noise if isinstance(noise, str) else f"{noise:g}"
    return (f"{scenario:<12} {policy:<10} {noise:>5} {t.robots or '':>2} {t.episodes:>8} {t.robot_steps:>12} "
            f"{t.coll_eps:>8} {t.rr:>4} {t.ro:>4} {t.rw:>4} {_m(t.min_rr):>7} {_m(t.min_ro):>7} {interv:>7} {unver:>10} "
            f"{t.success:>7} {t.timeout:>7} {'yes' if t.wiring else 'no':>6} {t.seconds:>6.0f}")


def _shown(path: str) -> str:
    """``path`` relative to the repository when it lies inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def main(argv: list[str] | None = None, out: Callable[[str], None] = print) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per cell (default 20)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="time budget of the whole run, shared equally by the cells (default: none)")
    parser.add_argument("--worlds", type=int, default=16, help="worlds stepped as one batch per cell (default 16)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.05],
                        help="LiDAR range noise std in metres, one set of cells each (default 0 0.05)")
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES))
    parser.add_argument("--scenarios", nargs="+", default=None, help="a subset of the suite's scenarios (default all)")
    parser.add_argument("--suite", default="suite", help="the mixture whose scenarios are run (default suite)")
    parser.add_argument("--as-suite", action="store_true",
                        help="build the scenarios as the suite does (its n_agents, etc.), not from their own files")
    parser.add_argument("--n-agents", type=int, default=None, help="robots per world in every scenario")
    parser.add_argument("--config", default=str(ROOT / "zoo" / "ours.yml"), help="the config whose screen is used")
    parser.add_argument("--no-screen", action="store_true", help="run without the screen (the policies collide)")
    parser.add_argument("--turn-noise", type=float, default=0.1,
                        help="noise on the turn rate of toward, chase and goal, fraction of w_max (default 0.1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--output", default=None, help="also write the table as CSV here")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.worlds < 1 or (args.minutes is not None and args.minutes <= 0):
        parser.error("--episodes and --worlds must be >= 1, --minutes > 0")

    cfg = None if args.no_screen else load_config(args.config)
    screen = None if cfg is None or cfg.screen is None else cfg  # a config without a screen runs without
    cells = [(noise, scen, pol) for noise in args.noise
             for scen in scenarios(args.suite, args.n_agents, args.as_suite, noise, args.scenarios)
             for pol in args.policies]
    share = float("inf") if args.minutes is None else args.minutes * 60.0 / len(cells)
    out(f"screen_stress: {len(cells)} cells = {len(args.noise)} noise x "
        f"{len({c[1].name for c in cells})} scenarios x {len(args.policies)} policies")
    out(f"command: benchmarks/screen_stress.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    budget = f"{args.episodes} episodes per cell"
    if args.minutes is not None:
        budget += f" or {share:.0f} s per cell ({args.minutes:g} min in all), whichever first"
    out(f"budget: {budget}; {args.worlds} worlds per batch; seed {args.seed}; turn noise {args.turn_noise:g} w_max")
    if screen is None:
        how = "none (--no-screen)" if args.no_screen else f"none ({args.config} has no screen)"
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CBLFWiringWarning)
            c = screen_config(screen, coop_nav_v0.parallel_env(cells[0][1]))
        how = (f"{_shown(args.config)}: CBLFConfig.from_env(world, **{screen.screen}): r_safe {c.r_safe:g} m, horizon "
               f"{c.horizon_steps} x {c.dt:g} s, obstacle_speed {c.obstacle_speed:g} m/s, v_factors {list(c.v_factors)}, "
               f"fallback_turn {c.fallback_turn}")
    out(f"screen: {how}; compiled: {cblf_jit.AVAILABLE}")
    out(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
        f"cpus allowed {len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()}")
    out("contact: robot centres < 2 x radius (min_rr), robot centre to a shape < radius (min_ro); "
        f"radius {cells[0][1].robot.radius:g} m")
    out("")
    out(HEADER)
    rows, total = [], Tally(screened=screen is not None)
    t_start = time.perf_counter()
    for c, (noise, scen, pol) in enumerate(cells):
        t = run_cell(scen, pol, screen, args.worlds, args.episodes, share, args.seed + SEED_STRIDE * c, args.turn_noise)
        total.add(t)
        rows.append(row_of(scen.name, pol, noise, t))
        out(line_of(scen.name, pol, noise, t))
    wall = time.perf_counter() - t_start
    total.seconds = wall
    rows.append(row_of("total", "", "", total))
    out(line_of("total", "", "", total))
    out("")
    screened = (f"intervention rate {total.interv:.1%}, {total.unverified} unverified robot-steps" if screen is not None
                else "no screen")
    out(f"total: {total.episodes} episodes, {total.robot_steps} robot-steps, {total.coll_eps} collision episodes "
        f"({total.rr} robot-robot, {total.ro} robot-obstacle, {total.rw} robot-wall contacts), "
        f"min robot-robot centre distance {_m(total.min_rr)} m, min robot-shape distance {_m(total.min_ro)} m, "
        f"{screened}, wall time {wall:.0f} s")
    if args.output:
        with open(args.output, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return 1 if total.coll_eps or total.rr or total.ro or total.rw else 0


if __name__ == "__main__":
    sys.exit(main())
