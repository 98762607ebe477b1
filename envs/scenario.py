"""Scenario configuration: world, robots, LiDAR, reward (eq. 2-6) and the layout family.

A scenario is a YAML file under ``envs/scenarios/`` (``random``, ``swap``, ``corridor``,
``sudden_stop``, ``dense``, ``circle``, and the mixture ``suite``), any YAML path in the same
format, or a world in ir-sim's YAML format (detected by its top-level ``world`` / ``robot`` keys,
see :mod:`envs.irsim`). Keyword overrides win over file values; nested mappings (``reward``,
``robot``, ...) merge.

A *mixture* (``layout: mixture``) lists scenarios with weights; every episode of every world
draws one of them, and, with ``arrival_distances``, one arrival distance. The robots, LiDAR,
reward, ``dt``, ``n_agents``, ``n_max`` and ``comm_range`` are the mixture's own (they are applied
to every component), so that one policy and one observation layout serve all of them; any other
key the mixture sets (``t_max=30``, ...) applies to every component too, the rest (world size,
episode length, layout parameters) is each component's own.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from envs.spec import LidarSpec, RobotSpec
from gbsrl_sb3.dataclass_io import check_keys, from_dict, merge, read_yaml_mapping
from gbsrl_sb3.layout import ObsLayout

SCENARIO_DIR = Path(__file__).parent / "scenarios"
LAYOUTS = ("random", "swap", "corridor", "sudden_stop", "crossing", "fixed", "mixture")
SHARED_KEYS = ("n_agents", "n_max", "max_neighbours", "slot_order", "dt", "comm_range", "arrival_distance", "robot",
               "lidar", "reward")
"""Keys of a mixture always applied to every component scenario (defaults included)."""
OWN_KEYS = ("name", "layout", "mixture", "arrival_distances", "component_overrides", "evaluate_on")
"""Keys of a mixture that are its own; every other key it sets applies to its components too."""
SLOT_ORDERS = ("index", "distance", "shuffled")
"""How the other robots fill the slots of a row after the ego (:attr:`ScenarioConfig.slot_order`)."""
GUIDES = ("none", "map")
"""What a row's goal is (:attr:`ScenarioConfig.guide`): the goal, or a waypoint of a map-based guide."""


@dataclass(frozen=True)
class RewardConfig:
    """Coefficients of the reward eq. (2)-(6). The paper gives no values: these are ours."""

    beta_A: float = 10.0
    """Arrival bonus, paid once on the step a robot arrives (eq. 3)."""
    beta_C: float = -10.0
    """Collision penalty for each robot that collides (eq. 3)."""
    w0: float = 10.0
    """Weight of the robot's own distance reduction Delta d_i (eq. 4), per metre."""
    w1: float = 0.01
    """Step cost subtracted every step (eq. 4)."""
    w2: float = 2.0
    """Weight of the team's mean distance reduction (eq. 4)."""
    w3: float = 1.0
    """Weight of the team's maximum distance reduction (eq. 4)."""
    w4: float = 5.0
    """Extra weight of Delta d_i once any robot has arrived (eq. 4)."""
    l0: float = 0.2
    """Innermost LiDAR tier in metres from the robot centre (eq. 5)."""
    l1: float = 0.3
    """Middle LiDAR tier (eq. 5)."""
    l2: float = 0.45
    """Outer LiDAR tier (eq. 5)."""
    beta1: float = -0.3
    """Penalty for l_min < l0 (eq. 5)."""
    beta2: float = -0.1
    """Penalty for l0 <= l_min < l1 (eq. 5)."""
    beta3: float = -0.03
    """Penalty for l1 <= l_min < l2 (eq. 5)."""
    beta_w: float = -0.02
    """Penalty per rad/s of |w| (eq. 6)."""
    beta_S: float = -0.05
    """Spin penalty: v below ``spin_v`` x v_max while |w| is above ``spin_w`` x w_max (eq. 6)."""
    beta_st: float = -0.02
    """Stagnation penalty: a robot not yet arrived with v below ``stagnation_v`` x v_max (eq. 6)."""
    spin_v: float = 0.1
    """Fraction of v_max below which a turning robot counts as spinning."""
    spin_w: float = 0.5
    """Fraction of w_max above which a slow robot counts as spinning."""
    stagnation_v: float = 0.2
    """Fraction of v_max below which a robot counts as stagnating."""

    def __post_init__(self) -> None:
        if not (0 <= self.l0 <= self.l1 <= self.l2):
            raise ValueError(f"reward.l0/l1/l2 must satisfy 0 <= l0 <= l1 <= l2, got {self.l0}, {self.l1}, {self.l2}")
        if not (self.beta1 <= self.beta2 <= self.beta3 <= 0):
            raise ValueError(
                f"reward.beta1/beta2/beta3 must satisfy beta1 <= beta2 <= beta3 <= 0 (eq. 5), "
                f"got {self.beta1}, {self.beta2}, {self.beta3}"
            )


@dataclass(frozen=True)
class RandomLayout:
    """Random starts, goals and obstacles with feasible placement.

    Obstacles are placed so that their bounding disks, inflated by ``passage`` / 2, are
    disjoint and clear of the walls: the free space is then connected for a robot narrower
    than ``passage``, so every goal is reachable. Starts and goals keep ``clearance`` from
    every obstacle and ``2 * radius + clearance`` from each other.
    """

    n_circles: int = 2
    """Number of round obstacles."""
    n_rectangles: int = 2
    """Number of rotated rectangular obstacles."""
    size: tuple[float, float] = (0.3, 0.8)
    """Range of obstacle sizes: circle diameter, rectangle side lengths (metres)."""
    passage: float = 0.6
    """Minimum free gap between any two obstacles and between obstacles and walls."""
    clearance: float = 0.25
    """Minimum gap between a start or goal and any obstacle or wall."""
    min_goal_distance: float = 2.0
    """Minimum start-to-goal distance."""
    max_goal_distance: float = 5.0
    """Maximum start-to-goal distance."""
    max_tries: int = 2000
    """Rejection-sampling attempts before giving up with an error."""
    tile: tuple[float, float] | None = None
    """Draw the world as a grid of tiles of about this size (width, height in metres; the world's
    sides split into ``round(side / tile)`` equal tiles), each drawn as a world of this layout
    without walls: its share of the obstacles (circles and rectangles dealt round-robin), and the
    robots ``i`` with ``i mod tiles`` its index, their starts and goals inside it. Each robot then
    meets the task of a tile-sized world (its start-goal distance, the obstacles around it), and
    observes its own position about its tile's centre; the robots and obstacles of the other
    tiles are there too, and the world's walls only at its border. None (default): one world."""

    def __post_init__(self) -> None:
        if self.n_circles < 0 or self.n_rectangles < 0:
            raise ValueError("random.n_circles / n_rectangles must be >= 0")
        if self.tile is not None and (len(self.tile) != 2 or not min(self.tile) > 0):
            raise ValueError(f"random.tile: must be two sides > 0 (width, height in metres) or null, got {self.tile}")
        if not 0 < self.size[0] <= self.size[1]:
            raise ValueError(f"random.size must be 0 < low <= high, got {self.size}")
        if not 0 < self.min_goal_distance <= self.max_goal_distance:
            raise ValueError("random.min_goal_distance must be > 0 and <= random.max_goal_distance")


@dataclass(frozen=True)
class SwapLayout:
    """Antipodal swap: robots evenly spaced on a circle, each goal diametrically opposite."""

    radius: float = 2.2
    """Radius of the circle in metres (centred in the world)."""
    jitter: float = 0.2
    """Random rotation of the whole formation, in radians (uniform in +-jitter)."""
    pillar: float = 0.0
    """Radius of an optional pillar in the centre (0 = none)."""


@dataclass(frozen=True)
class CorridorLayout:
    """A narrow corridor through a wall across the world; half the robots cross each way."""

    gap: float = 0.8
    """Width of the corridor in metres."""
    length: float = 1.0
    """Length of the corridor (thickness of the wall) in metres."""
    margin: float = 1.0
    """Distance of the start and goal rows from the world's left / right edges."""
    offset: float = 0.0
    """The corridor's centre line is drawn per episode within +- ``offset`` metres of the world's
    (uniformly), while the robots' rows stay about the world's: a robot must find a gap that is
    not on its way. 0: the corridor on the world's centre line (nothing drawn)."""

    def __post_init__(self) -> None:
        for key in ("gap", "length", "margin", "offset"):
            value, zero_ok = getattr(self, key), key == "offset"
            real = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not real or not (value >= 0 if zero_ok else value > 0):
                raise ValueError(f"corridor.{key}: must be a number {'>=' if zero_ok else '>'} 0 (metres), got {value!r}")


@dataclass(frozen=True)
class SuddenStopLayout:
    """Robots in a column: the leaders' goals lie on the trailing robots' straight path
    (paper Fig. 3), so trailing robots meet robots that have just stopped."""

    spacing: float = 0.7
    """Distance between consecutive robots in the column and between consecutive goals."""
    lateral: float = 0.5
    """Lateral offset between the column and the goals of alternate robots."""
    margin: float = 0.8
    """Distance of the column's tail from the world's left edge."""


@dataclass(frozen=True)
class CrossingLayout:
    """Crossing flows through a field of round obstacles: robots alternate between a west-to-east
    flow (starts on a line ``margin`` from the west wall) and a south-to-north flow, each goal
    straight across the world, so the two flows cross in the middle.

    The obstacles lie in the central square that keeps ``clearance`` from the start and goal
    lines, a ``passage`` apart from each other: the free space stays connected (as in
    :class:`RandomLayout`), so every goal is reachable.
    """

    n_obstacles: int = 6
    """Number of round obstacles in the middle."""
    size: tuple[float, float] = (0.3, 0.6)
    """Range of obstacle diameters (metres)."""
    margin: float = 0.6
    """Distance of the start and goal lines from the walls."""
    passage: float = 0.6
    """Minimum free gap between two obstacles."""
    clearance: float = 0.4
    """Minimum gap between an obstacle and the start / goal lines."""
    jitter: float = 0.15
    """Random shift of every start along its line, and of its goal, in metres."""
    max_tries: int = 2000
    """Rejection-sampling attempts per obstacle before giving up with an error."""

    def __post_init__(self) -> None:
        if self.n_obstacles < 0:
            raise ValueError(f"crossing.n_obstacles: must be >= 0, got {self.n_obstacles}")
        if not 0 < self.size[0] <= self.size[1]:
            raise ValueError(f"crossing.size must be 0 < low <= high, got {self.size}")


@dataclass(frozen=True)
class MixtureItem:
    """One component of a mixture."""

    scenario: str
    """A shipped scenario name or a YAML path (not itself a mixture)."""
    weight: float = 1.0
    """Relative probability that an episode draws this scenario."""
    n_agents_choices: tuple[int, ...] | None = None
    """This component's robot counts, drawn per episode (see :attr:`ScenarioConfig.n_agents_choices`)
    when the mixture draws them (its own ``n_agents_choices`` is set; empty there: every component
    has ``n_agents`` robots); None: the mixture's."""

    def __post_init__(self) -> None:
        if not self.weight > 0:
            raise ValueError(f"mixture: weight of {self.scenario!r} must be > 0, got {self.weight}")


@dataclass(frozen=True)
class FixedRobot:
    """One robot of a fixed layout."""

    start: tuple[float, float, float]
    """Start pose (x, y, theta)."""
    goal: tuple[float, float]
    """Goal position (x, y)."""


@dataclass(frozen=True)
class FixedObstacle:
    """One obstacle of a fixed layout (world coordinates)."""

    shape: str
    """``circle``, ``rectangle``, ``polygon`` or ``linestring``."""
    name: str = ""
    """Name reported in ``info['collided_with']``."""
    center: tuple[float, float] = (0.0, 0.0)
    """Centre of a circle or rectangle."""
    radius: float = 0.0
    """Radius of a circle."""
    length: float = 0.0
    """Rectangle side along its body x axis."""
    width: float = 0.0
    """Rectangle side along its body y axis."""
    theta: float = 0.0
    """Rectangle heading in radians."""
    vertices: list[tuple[float, float]] = field(default_factory=list)
    """Vertices of a polygon (closed) or linestring (open)."""

    def __post_init__(self) -> None:
        shapes = ("circle", "rectangle", "polygon", "linestring")
        if self.shape not in shapes:
            raise ValueError(f"shape: {self.shape!r} is not one of {shapes}")
        if self.shape == "circle" and self.radius <= 0:
            raise ValueError(f"radius: a circle needs radius > 0, got {self.radius}")
        if self.shape == "rectangle" and (self.length <= 0 or self.width <= 0):
            raise ValueError(f"length/width: a rectangle needs both > 0, got {self.length}, {self.width}")
        need = {"polygon": 3, "linestring": 2}.get(self.shape, 0)
        if len(self.vertices) < need:
            raise ValueError(f"vertices: a {self.shape} needs at least {need}, got {len(self.vertices)}")


@dataclass(frozen=True)
class FixedLayout:
    """Starts, goals and obstacles given explicitly (also what ir-sim worlds load into)."""

    robots: list[FixedRobot] = field(default_factory=list)
    """The robots, in agent order."""
    obstacles: list[FixedObstacle] = field(default_factory=list)
    """The static obstacles."""


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines a cooperative-navigation task."""

    name: str = "random"
    """Scenario name, shown in renders and logs."""
    layout: str = "random"
    """Layout family: one of :data:`LAYOUTS` (``random``, ``swap``, ``corridor``, ``sudden_stop``,
    ``crossing``, ``fixed`` or ``mixture``)."""
    n_agents: int = 4
    """Number of robots N (1 <= N <= n_max); with ``n_agents_choices``, the most an episode holds:
    the rows a world has."""
    n_agents_choices: tuple[int, ...] = ()
    """Robot counts drawn uniformly per episode, each between 1 and ``n_agents`` (a range is the
    list of its values, e.g. ``[2, 3, 4, 5, 6, 7, 8]``); empty: always ``n_agents``. A world keeps
    ``n_agents`` rows: the robots beyond the episode's count are absent (parked far outside the
    world, arrived from the start, every entry of their rows zero, invisible to every other
    robot's LiDAR, rows and collisions, ``info["absent"]``), so that training meets a topology
    that changes from one episode to the next."""
    slot_order: str = "index"
    """Which other robot fills each slot of a row after the ego: ``index`` (robot order),
    ``distance`` (nearest first, ties by index) or ``shuffled`` (a random order drawn per episode
    and world, so that no slot means a fixed robot); absent robots come last. Rows of
    ``max_neighbours`` are always nearest first (``index`` or ``distance``)."""
    n_max: int = 8
    """Number of observation slots N_max: policies built for n_max run with any N <= n_max (with
    ``max_neighbours``: the ego and its neighbours, ``max_neighbours + 1``, for any N)."""
    max_neighbours: int | None = None
    """K: each observation row holds the ego and its K nearest robots within R_c (eq. 9; ties by
    index) instead of every robot of the world, in the same layout with ``n_max = K + 1`` slots,
    so that a row's size does not grow with N and a step is O(N) (``envs.engine``); a policy
    trained on the full rows of ``n_max = K + 1`` reads them as they are. None (default): every
    robot in every row."""
    width: float = 6.0
    """World width in metres (x from 0 to width)."""
    height: float = 6.0
    """World height in metres (y from 0 to height)."""
    boundary_walls: bool = True
    """Whether the world's border is a wall (ir-sim worlds declare their walls instead)."""
    dt: float = 0.1
    """Control period in seconds."""
    t_max: int = 400
    """Episode length T_max in steps; reaching it is a timeout (truncation)."""
    arrival_distance: float = 0.3
    """A robot has arrived once this close to its goal (1.0 / 0.8 / 0.3 m in table I)."""
    comm_range: float = 2.0
    """Communication range R_c: edge (i, j) iff ||p_i - p_j|| <= R_c."""
    guide: str = "none"
    """``none``: every row holds its robot's goal (the paper). ``map``: a robot whose straight way to its
    goal is blocked by the static obstacles sees a waypoint of its shortest path instead
    (:mod:`envs.guide`; a deployment option beyond the paper); the reward and arrival keep the goal."""
    position_scale: float | None = None
    """Metres per unit of the position features of an observation (own x, y about the world
    centre, relative goal, relative poses E_ij); None = half the larger world side. A policy
    evaluated in a larger world than it was trained in keeps its training scale (see
    :func:`gbsrl_sb3.run.scale.grown_world`)."""
    robot: RobotSpec = field(default_factory=RobotSpec)
    """Robot footprint and actuator limits (shared by all robots)."""
    lidar: LidarSpec = field(default_factory=LidarSpec)
    """LiDAR geometry (shared by all robots)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward coefficients."""
    random: RandomLayout = field(default_factory=RandomLayout)
    """Parameters of the ``random`` layout."""
    swap: SwapLayout = field(default_factory=SwapLayout)
    """Parameters of the ``swap`` layout."""
    corridor: CorridorLayout = field(default_factory=CorridorLayout)
    """Parameters of the ``corridor`` layout."""
    sudden_stop: SuddenStopLayout = field(default_factory=SuddenStopLayout)
    """Parameters of the ``sudden_stop`` layout."""
    fixed: FixedLayout = field(default_factory=FixedLayout)
    """Parameters of the ``fixed`` layout."""
    crossing: CrossingLayout = field(default_factory=CrossingLayout)
    """Parameters of the ``crossing`` layout."""
    mixture: tuple[MixtureItem, ...] = ()
    """Components of the ``mixture`` layout (see the module docstring)."""
    arrival_distances: tuple[float, ...] = ()
    """Arrival distances drawn uniformly per episode (empty: always ``arrival_distance``); e.g.
    the three of Table I, so that a policy meets robots parked at every distance from their goals."""
    evaluate_on: str | None = None
    """The scenario (a shipped name or YAML path) that a run trained on this one is evaluated on
    when no other is asked for: a training mixture that reweights another names it, so that
    Table I meets every method on the same episodes. None: the scenario itself."""
    component_overrides: dict[str, Any] = field(default_factory=dict)
    """A mixture's explicitly set keys (in its file or as overrides), applied to every component
    on top of :data:`SHARED_KEYS`; filled in by :func:`load_scenario`."""

    def __post_init__(self) -> None:
        for key, allowed in (("layout", LAYOUTS), ("slot_order", SLOT_ORDERS), ("guide", GUIDES)):
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key}: {getattr(self, key)!r} is not one of {allowed}")
        if (self.layout == "mixture") != bool(self.mixture):
            raise ValueError("mixture: a mixture needs layout: mixture and at least one component, and only a mixture "
                             f"lists components (layout is {self.layout!r}, {len(self.mixture)} components)")
        if any(d <= 0 for d in self.arrival_distances):
            raise ValueError(f"arrival_distances: every distance must be > 0, got {list(self.arrival_distances)}")
        _check_evaluate_on(self.evaluate_on)
        if not self.n_max >= 1:
            raise ValueError(f"n_max: must be >= 1, got {self.n_max}")
        self._check_neighbours()
        if self.slot_order == "shuffled" and self.max_neighbours is not None:
            raise ValueError("slot_order: rows of max_neighbours are nearest first; shuffled needs max_neighbours: null")
        bad = [n for n in self.n_agents_choices
               if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= self.n_agents]
        if bad:
            raise ValueError(f"n_agents_choices: every count must be an integer between 1 and n_agents={self.n_agents} "
                             f"(the rows of a world), got {list(self.n_agents_choices)}")
        if self.layout == "fixed" and len(self.fixed.robots) < self.n_agents:
            raise ValueError(f"n_agents: the fixed layout has {len(self.fixed.robots)} robots, n_agents is {self.n_agents}")
        for key in ("width", "height", "dt", "arrival_distance", "comm_range", "position_scale"):
            if getattr(self, key) is not None and getattr(self, key) <= 0:
                raise ValueError(f"{key}: must be > 0, got {getattr(self, key)}")
        if self.t_max < 1:
            raise ValueError(f"t_max: must be >= 1, got {self.t_max}")
        half, reach = self.height / 2, self.corridor.gap / 2 + self.corridor.offset
        if self.layout == "corridor" and reach >= half:
            raise ValueError(f"corridor: gap / 2 + offset ({reach:g} m) must stay below half the world's height "
                             f"({half:g} m), so that a wall stands on both sides of the corridor")
        room = 2 * (self.random.clearance + self.robot.radius)
        if self.layout == "random" and min(self.width, self.height) <= room:
            raise ValueError(f"width/height: a random world needs both > 2 (random.clearance + robot.radius) = {room:g} m, "
                             f"got {self.width:g} x {self.height:g}")
        if self.layout == "random" and self.random.tile is not None and min(tile_sides(self)) <= room:
            raise ValueError(f"random.tile: a tile needs both sides > 2 (random.clearance + robot.radius) = {room:g} m, "
                             f"got {self.random.tile} ({tile_sides(self)[0]:g} x {tile_sides(self)[1]:g} m in this world)")

    @property
    def obs_layout(self) -> ObsLayout:
        """The layout of this scenario's observation rows: ``n_max`` slots of the LiDAR's beams, nearest
        rows (:class:`~gbsrl_sb3.layout.ObsLayout` ``nearest``) with ``max_neighbours``."""
        return ObsLayout(self.n_max, self.lidar.n_beams, nearest=self.max_neighbours is not None)

    def _check_neighbours(self) -> None:
        """``n_agents`` against ``n_max``, and ``max_neighbours`` (see their docstrings)."""
        k = self.max_neighbours
        if k is None:
            if not 1 <= self.n_agents <= self.n_max:
                raise ValueError(f"n_agents: must be between 1 and n_max={self.n_max}, got {self.n_agents}")
            return
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"max_neighbours: must be an integer >= 1 (the nearest robots within R_c a row holds) or "
                             f"null, got {k!r}")
        if self.n_max != k + 1:
            raise ValueError(f"n_max: with max_neighbours={k} a row holds the ego and {k} neighbours, n_max must be "
                             f"{k + 1}, got {self.n_max}")
        if self.n_agents < 1:
            raise ValueError(f"n_agents: must be >= 1, got {self.n_agents}")


def tile_sides(cfg: ScenarioConfig) -> tuple[float, float, int, int]:
    """The tiles of a ``random.tile`` world: ``(tile width, tile height, tiles along x, tiles along y)``.

    :param cfg: a scenario with ``random.tile`` set
    """
    nx = max(1, round(cfg.width / cfg.random.tile[0]))
    ny = max(1, round(cfg.height / cfg.random.tile[1]))
    return cfg.width / nx, cfg.height / ny, nx, ny


def mixture_components(cfg: ScenarioConfig) -> list[ScenarioConfig]:
    """The component scenarios of a mixture, each with the mixture's shared keys applied.

    :param cfg: a ``layout: mixture`` scenario
    :return: one config per component, in order
    """
    shared = merge({key: _as_data(getattr(cfg, key)) for key in SHARED_KEYS}, dict(cfg.component_overrides))
    out = []
    for k, item in enumerate(cfg.mixture):
        own = {"n_agents_choices": []} if not cfg.n_agents_choices else {} if item.n_agents_choices is None else {
            "n_agents_choices": list(item.n_agents_choices)}  # a mixture that draws no N: no component does
        try:
            comp = load_scenario(item.scenario, **merge(shared, own))
        except (ValueError, TypeError, FileNotFoundError) as err:
            raise ValueError(f"mixture[{k}] ({item.scenario!r}): {err}") from err
        if comp.layout == "mixture":
            raise ValueError(f"mixture[{k}] ({item.scenario!r}): a mixture cannot contain a mixture")
        out.append(comp)
    return out


def _as_data(value: Any) -> Any:
    """A dataclass field value as plain YAML data (nested dataclasses as dicts)."""
    from dataclasses import asdict, is_dataclass

    return asdict(value) if is_dataclass(value) else value


def _check_evaluate_on(value: Any) -> None:
    """Refuse an ``evaluate_on`` that names no scenario (:attr:`ScenarioConfig.evaluate_on`).

    :param value: the key's value
    """
    if value is not None and not (isinstance(value, str)
                                  and (value in scenario_names() or Path(value).suffix in (".yaml", ".yml"))):
        raise ValueError(f"evaluate_on: {value!r} is neither a YAML path nor one of {scenario_names()}")


def scenario_names() -> list[str]:
    """Names of the scenario files shipped under ``envs/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(scenario: str | Path = "random", *, irsim_seed: int | None = None, **overrides: Any) -> ScenarioConfig:
    """Resolve a scenario name or file, apply keyword overrides, validate.

    :param scenario: a shipped name (see :func:`scenario_names`) or a path to a YAML file in
        this format or in ir-sim's world format
    :param irsim_seed: seed of an ir-sim world's random draws, as ``irsim.make(path, seed=...)``
        draws them; None: the file's ``custom.seed`` (:func:`envs.irsim.irsim_to_scenario`)
    :param overrides: top-level keys of :class:`ScenarioConfig`; mappings merge into the file's
    :return: the validated configuration
    """
    from envs.irsim import irsim_to_scenario, is_irsim_world

    path = Path(scenario)
    if path.suffix not in (".yaml", ".yml"):
        if str(scenario) not in scenario_names():
            raise ValueError(f"scenario: {scenario!r} is neither a file nor one of {scenario_names()}")
        path = SCENARIO_DIR / f"{scenario}.yaml"
    data = read_yaml_mapping(path, "scenario file")
    if is_irsim_world(data):
        data = irsim_to_scenario(data, where=str(path), seed=irsim_seed)
    check_keys(overrides, [f.name for f in fields(ScenarioConfig)], f"{path}")  # None values too: never recorded unread
    file_n = data.get("layout") == "fixed" and "n_agents" in data  # a fixed-layout file may use fewer robots
    data = merge(data, {k: v for k, v in overrides.items() if v is not None})
    if data.get("layout") == "fixed" and "n_agents" not in overrides and not file_n:
        data["n_agents"] = len(data.get("fixed", {}).get("robots", []))
    if data.get("layout") == "mixture":  # every key the mixture sets applies to its components
        data["component_overrides"] = {k: v for k, v in data.items() if k not in OWN_KEYS}
    return from_dict(ScenarioConfig, data, where=str(path))
