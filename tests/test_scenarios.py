"""The scenario suite: crossing flows (dense), the circle swap, mixtures and per-episode arrival distances."""

from __future__ import annotations

import collections
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs import coop_nav_v0
from envs.scenario import load_scenario, mixture_components
from envs.vector import CoopNavVectorEnv
from envs.worlds import WorldSampler, make_world
from gbsrl_sb3.run.evaluate import evaluate_run
from gbsrl_sb3.store.rundir import read_eval_file


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 8))
def test_crossing_flows_cross_and_obstacles_keep_their_gaps(seed, n):
    cfg = load_scenario("dense", n_agents=n)
    p, r = cfg.crossing, cfg.robot.radius
    w = make_world(cfg, np.random.default_rng(seed))
    east = np.arange(n) % 2 == 0
    np.testing.assert_allclose(w.starts[east, 0], p.margin)  # west line, heading east, goal on the east line
    np.testing.assert_allclose(w.goals[east, 0], cfg.width - p.margin)
    np.testing.assert_allclose(w.starts[east, 2], 0.0)
    np.testing.assert_allclose(w.starts[~east, 1], p.margin)  # south line, heading north
    np.testing.assert_allclose(w.goals[~east, 1], cfg.height - p.margin)
    np.testing.assert_allclose(w.starts[~east, 2], np.pi / 2)
    c = w.circles
    assert len(c) == p.n_obstacles
    gaps = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1]) - c[:, None, 2] - c[None, :, 2]
    assert (gaps + np.eye(len(c)) * 9 >= p.passage - 1e-9).all()  # a passage between any two obstacles
    edge = p.margin + r + p.clearance  # clear of the start / goal lines by `clearance`
    assert (c[:, :2] - c[:, 2:] >= edge - 1e-9).all() and (c[:, :2] + c[:, 2:] <= cfg.width - edge + 1e-9).all()
    assert (w.clearance(w.starts[:, :2]) >= r).all() and (w.clearance(w.goals) > r).all()


def test_circle_swap_is_antipodal_around_a_pillar():
    cfg = load_scenario("circle")
    w = make_world(cfg, np.random.default_rng(0))
    centre = np.array([cfg.width, cfg.height]) / 2
    np.testing.assert_allclose(np.linalg.norm(w.starts[:, :2] - centre, axis=1), cfg.swap.radius)
    np.testing.assert_allclose(w.goals - centre, -(w.starts[:, :2] - centre))  # diametrically opposite
    assert cfg.n_agents == 8 and w.circles.tolist() == [[*centre, cfg.swap.pillar]]


def test_mixture_draws_components_by_weight_and_applies_the_shared_keys():
    cfg = load_scenario("suite", n_agents=3, robot={"radius": 0.12})
    comps = mixture_components(cfg)
    assert [c.name for c in comps] == ["random", "swap", "corridor", "sudden_stop", "dense", "circle"]
    assert all(c.n_agents == 3 and c.n_max == 8 and c.robot.radius == 0.12 for c in comps)
    sampler, rng = WorldSampler(cfg), np.random.default_rng(0)
    worlds = [sampler.draw(rng) for _ in range(1600)]
    names = collections.Counter(w.config.name for w in worlds)
    weights = {item.scenario: item.weight for item in cfg.mixture}
    for name, count in names.items():  # within 4 sigma of the weight's share
        p = weights[name] / sum(weights.values())
        assert abs(count / 1600 - p) < 4 * np.sqrt(p * (1 - p) / 1600), (name, count)
    arrivals = collections.Counter(w.arrival_distance for w in worlds)
    assert set(arrivals) == {1.0, 0.8, 0.3} and min(arrivals.values()) > 450
    assert all(len(w.starts) == 3 for w in worlds)


def test_plain_scenarios_draw_what_make_world_draws():
    cfg = load_scenario("random")
    a = WorldSampler(cfg).draw(np.random.default_rng(7))
    b = make_world(cfg, np.random.default_rng(7))
    assert a.starts.tobytes() == b.starts.tobytes() and a.config is None and a.arrival_distance is None


def test_episode_uses_its_drawn_arrival_distance_and_scene():
    # one robot parked 0.9 m from its goal: it has arrived iff the episode drew 1.0 m
    env = coop_nav_v0.parallel_env("random", layout="fixed", n_agents=1, boundary_walls=False, arrival_distances=[1.0, 0.3],
                                   fixed={"robots": [{"start": [1.0, 1.0, 0.0], "goal": [1.9, 1.0]}]})
    seen = set()
    for seed in range(20):
        env.reset(seed=seed)
        *_, infos = env.step({"robot_0": np.array([-1.0, 0.0], np.float32)})
        seen.add((env.arrival_distance, infos["robot_0"]["arrived"]))
    assert seen == {(1.0, True), (0.3, False)}


def test_mixture_worlds_of_different_sizes_observe_in_their_own_frame():
    env = coop_nav_v0.parallel_env("suite")
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        scene = env.scene
        x = env.layout.split(obs["robot_0"][None]).nodes[0, 0, env.layout.state_slice][0]
        scale = 0.5 * max(scene.width, scene.height)
        assert x == pytest.approx((env.pose[0, 0] - scene.width / 2) / scale, abs=1e-6)
        assert env.batch.t_max[0] == scene.t_max


def test_batched_mixture_matches_one_world_at_a_time():
    cfg = load_scenario("suite", t_max=30)  # a key the mixture sets applies to every component
    assert {c.t_max for c in mixture_components(cfg)} == {30}
    assert {c.t_max for c in mixture_components(load_scenario("suite"))} == {400, 500, 600}  # else their own
    venv = CoopNavVectorEnv(cfg, 4)
    obs = venv.reset(seed=3)[0]
    singles = [coop_nav_v0.parallel_env(cfg) for _ in range(4)]
    ref = np.concatenate([np.stack(list(e.reset(seed=3 + k)[0].values())) for k, e in enumerate(singles)])
    assert obs.tobytes() == ref.tobytes()
    assert len({e.scene.name for e in singles}) > 1  # the batch holds different scenarios (padded shapes)


@pytest.mark.parametrize("data, match", [
    ({"layout": "mixture"}, "at least one component"),
    ({"mixture": [{"scenario": "random"}]}, "layout: mixture"),
    ({"layout": "mixture", "mixture": [{"scenario": "random", "weight": 0}]}, "weight of 'random' must be > 0"),
    ({"layout": "mixture", "mixture": [{"scenario": "nowhere"}]}, r"mixture\[0\] \('nowhere'\)"),
    ({"layout": "mixture", "mixture": [{"scenario": "suite"}]}, "cannot contain a mixture"),
    ({"arrival_distances": [1.0, -0.3]}, "arrival_distances"),
])
def test_bad_mixtures_name_the_key(data, match):
    with pytest.raises(ValueError, match=match):
        coop_nav_v0.parallel_env("random", **data)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_an_offset_corridor_draws_its_gap_off_the_robots_way_and_none_keeps_the_worlds(seed):
    cfg = load_scenario("corridor_offset")
    p, ym = cfg.corridor, cfg.height / 2
    w = make_world(cfg, np.random.default_rng(seed))
    south, north = w.polygons
    lo, hi = south[:, 1].max(), north[:, 1].min()  # the gap between the walls
    assert hi - lo == pytest.approx(p.gap) and abs((lo + hi) / 2 - ym) <= p.offset + 1e-12
    assert south[:, 1].min() == 0.0 and north[:, 1].max() == cfg.height  # walls on both sides, floor to ceiling
    plain = make_world(load_scenario("corridor_offset", corridor={**vars(p), "offset": 0.0}), np.random.default_rng(seed))
    ref = make_world(load_scenario("corridor"), np.random.default_rng(seed))
    assert np.array_equal(plain.starts, ref.starts) and np.array_equal(plain.goals, ref.goals)
    assert all(np.array_equal(a, b) for a, b in zip(plain.polygons, ref.polygons))  # no offset: the corridor's worlds
    np.testing.assert_array_equal(w.starts, ref.starts)  # the robots' rows do not move with the gap


def test_corridor_worlds_are_those_drawn_before_the_offset_existed():
    import hashlib

    digest = hashlib.sha256()
    for name in ("corridor", "door", "corridor_long"):
        for seed in range(20):
            w = make_world(load_scenario(name), np.random.default_rng(seed))
            for a in (w.starts, w.goals, *w.polygons):
                digest.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    # the same 60 worlds drawn by the code of 846b6c6 (0.4, before corridor.offset)
    assert digest.hexdigest() == "84fd02bfa22fe00521ce474205d05f8ace1171dece86222eb974fed7b1e9f5b2"


@pytest.mark.parametrize("corridor, match", [
    ({"offset": -0.1}, r"corridor\.offset: must be a number >= 0 \(metres\), got -0\.1"),
    ({"gap": 0.0}, r"corridor\.gap: must be a number > 0"),
    ({"offset": 2.3}, r"gap / 2 \+ offset \(2\.7 m\) must stay below half the world's height"),
])
def test_bad_corridors_name_the_key_when_the_scenario_loads(corridor, match):
    with pytest.raises(ValueError, match=match):
        load_scenario("corridor", corridor=corridor)


def test_a_corridor_offset_that_is_no_number_names_the_file_and_the_key():
    with pytest.raises(TypeError, match=r"corridor\.yaml: corridor\.offset: expected a number, got NoneType None"):
        load_scenario("corridor", corridor={"offset": None})


def test_a_reweighted_mixture_names_the_suite_for_its_evaluation_and_keeps_it_from_its_components():
    hard = load_scenario("suite_hard")
    assert hard.evaluate_on == "suite" and load_scenario("suite").evaluate_on is None
    assert "evaluate_on" not in hard.component_overrides  # the mixture's own key, not its corridors'
    with pytest.raises(ValueError, match="evaluate_on: 'nowhere' is neither a YAML path nor one of"):
        load_scenario("suite", evaluate_on="nowhere")


def test_a_run_of_a_reweighted_mixture_is_evaluated_on_the_suite_into_eval_csv(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "results" / "runs" / "ours_hard" / "seed0"
    if not (shipped / "model.zip").is_file():
        pytest.skip("the shipped ours_hard run is not here")
    run = tmp_path / "ours_hard"  # trained on suite_hard, whose file says evaluate_on: suite
    shutil.copytree(shipped, run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    own = evaluate_run(run, episodes=3, arrivals=[1.0])
    asked = evaluate_run(run, episodes=3, arrivals=[1.0], scenario="suite", out=tmp_path / "asked.csv")
    assert read_eval_file(run / "eval.csv")[0].metrics["success_rate"] == own[0]["success_rate"]
    assert own[0]["scenario"] == "suite"
    assert own == asked  # the same cells as --scenario suite, bit for bit
