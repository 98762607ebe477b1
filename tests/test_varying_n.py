"""Episodes that draw their robot count (``n_agents_choices``) and the rows' slot order.

What a user relies on: a world of N robots padded with absent ones behaves, for its N robots,
exactly as the N-robot world does (rows, rewards, ends); absent robots are invisible, inactive
and have zero rows; both env paths agree bit for bit; the slot orders put the right robot in
every slot; bad values name their key.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

from envs.coop_nav import CoopNavEnv
from envs.engine import WorldBatch
from envs.scenario import load_scenario
from envs.vector import CoopNavVectorEnv
from envs.worlds import WorldSampler, make_world, pad_absent
from gbsrl_sb3.algos.active import can_act_next
from gbsrl_sb3.infos import info_flags


def _pair(scenario: str, n: int, alloc: int = 8, seed: int = 0, **keys):
    """The same n-robot world loaded twice: as it is, and padded to ``alloc`` rows of which the last are absent."""
    small = load_scenario(scenario, n_agents=n, n_max=8, **keys)
    big = load_scenario(scenario, n_agents=alloc, n_max=8, n_agents_choices=[n], **keys)
    world = make_world(small, np.random.default_rng(seed))
    padded = make_world(small, np.random.default_rng(seed))
    a, b = WorldBatch(small, 1), WorldBatch(big, 1)
    a.load([0], [world])
    b.load([0], [pad_absent(padded, alloc)])
    return a, b


@pytest.mark.parametrize("scenario, n, keys", [
    ("random", 3, {}), ("corridor", 5, {}), ("swap", 2, {"slot_order": "distance"}),
    ("dense", 6, {"slot_order": "distance"}), ("random", 1, {}),
    ("random", 4, {"max_neighbours": 7}),
])
def test_a_padded_world_plays_as_the_world_of_its_robots(scenario, n, keys):
    """Rows, collisions and ends of the present robots are those of the n-robot world bit for bit,
    for every step, and their rewards up to the rounding of a sum over 8 rows instead of n (numpy
    sums 8 numbers in another order); the absent robots' rows are zero and they never move or earn."""
    a, b = _pair(scenario, n, **keys)
    rng = np.random.default_rng(1)
    for t in range(120):
        assert np.array_equal(a.observe()[0], b.observe()[0, :n]), t
        assert not b.observe()[0, n:].any()
        act = rng.uniform(-1, 1, (1, 8, 2))
        ra, ca, ta, ua = a.step(act[:, :n])
        rb, cb, tb, ub = b.step(act)
        np.testing.assert_allclose(rb[:, :n], ra, rtol=0, atol=1e-12, err_msg=str(t))
        assert not rb[:, n:].any()
        assert np.array_equal(ca, cb[:, :n]) and (ta, ua) == (tb, ub), t
        np.testing.assert_allclose(b.team_return, a.team_return, rtol=0, atol=1e-12)
        assert np.array_equal(a.min_separation, b.min_separation, equal_nan=True)
        assert b.arrived[0, n:].all() and np.array_equal(b.pose[0, n:, :2], b.goals[0, n:])
        if ta[0] or ua[0]:
            break


def test_absent_robots_are_reported_and_inactive():
    """``info["absent"]`` on every step, the new episode's flags in the infos of a reset world, and
    an absent row never counts as one that can act."""
    env = CoopNavVectorEnv("suite_varn", n_worlds=3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(300):
        obs, _, term, trunc, infos = env.step(rng.uniform(-1, 1, (env.num_envs, 2)))
        absent = info_flags(infos, "absent")
        assert np.array_equal(absent, ~env.batch.present.ravel())  # after a reset: the new episode's
        can = can_act_next(np.array([i["arrived"] for i in infos]), term | trunc, absent)
        assert not can[absent].any()
        assert not obs[absent].any()
        resets += int((term | trunc).sum())
    assert resets > 0


def test_the_pettingzoo_env_passes_the_api_test_and_matches_the_vector_env():
    parallel_api_test(CoopNavEnv("suite_varn"), num_cycles=200)
    for order in ("index", "distance", "shuffled"):
        env = CoopNavEnv("suite_varn", slot_order=order)
        vec = CoopNavVectorEnv("suite_varn", n_worlds=1, slot_order=order)
        obs, infos = env.reset(seed=5)
        obs_v, _ = vec.reset(seed=5)
        assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), obs_v)
        assert [i["absent"] for i in infos.values()] == (~vec.batch.present[0]).tolist()
        rng = np.random.default_rng(2)
        for _ in range(400):
            if not env.agents:
                obs, _ = env.reset()
            act = rng.uniform(-1, 1, (8, 2))
            obs, rew, *_ = env.step(dict(zip(env.possible_agents, act)))
            obs_v, rew_v, term_v, trunc_v, infos_v = vec.step(act)
            rows = np.stack([obs[a] for a in env.possible_agents])
            ended = term_v[0] or trunc_v[0]  # the vector env has reset the world: its last rows are in the infos
            expect = np.stack([i["terminal_observation"] for i in infos_v]) if ended else obs_v
            assert np.array_equal(rows, expect)
            assert np.array_equal(np.array(list(rew.values()), dtype=np.float32), rew_v)


def test_the_sampler_draws_every_count_and_a_component_keeps_its_own():
    sampler = WorldSampler(load_scenario("suite_varn"))
    rng = np.random.default_rng(0)
    seen = Counter((w.config.name, w.n_present or len(w.starts)) for w in (sampler.draw(rng) for _ in range(1500)))
    assert {n for (name, n) in seen if name == "random"} == set(range(2, 9))
    assert {n for (name, n) in seen if name in ("dense", "circle")} == {8}
    # no draw: every component holds n_agents robots, whatever a component lists
    fixed = WorldSampler(load_scenario("suite_varn", n_agents=4, n_agents_choices=[]))
    assert {len(w.starts) for w in (fixed.draw(rng) for _ in range(100))} == {4}


def test_a_scenario_without_choices_draws_the_same_worlds():
    """The new keys draw nothing unless set: the suite's worlds are those :func:`make_world` draws."""
    cfg = load_scenario("random")
    a, b = WorldSampler(cfg).draw(np.random.default_rng(3)), make_world(cfg, np.random.default_rng(3))
    assert np.array_equal(a.starts, b.starts) and a.n_present is None and a.slot_keys is None


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), order=st.sampled_from(["distance", "shuffled"]), n=st.integers(2, 8))
def test_slots_hold_the_robots_the_order_names(seed, order, n):
    """Slot j of ego i holds the robot the order ranks j-th among the present ones (node columns
    identify a robot: its LiDAR ranges and own state)."""
    cfg = load_scenario("random", n_agents=8, n_max=8, n_agents_choices=[n], slot_order=order)
    env = CoopNavVectorEnv(cfg, n_worlds=1)
    obs, _ = env.reset(seed=seed)
    b = env.batch
    parts = env.layout.split(obs)
    nodes = parts.nodes  # [8, n_max, node_dim]
    own = nodes[np.arange(8), 0]  # every robot's own node (absent: zero)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        key = b.dists[0, i, others] if order == "distance" else b._slot_keys[0, others]
        ranked = [others[k] for k in np.argsort(key, kind="stable")]
        for slot, j in enumerate([i, *ranked]):
            assert np.array_equal(nodes[i, slot], own[j])
        assert parts.present[i].sum() == n and not nodes[i, n:].any()
    assert not obs[n:].any()


def test_shuffled_slots_hold_for_an_episode_and_change_between_episodes():
    env = CoopNavVectorEnv("random", n_worlds=1, n_agents=6, n_max=8, slot_order="shuffled")
    env.reset(seed=0)
    keys = [env.batch._slot_keys[0].copy()]
    env.step(np.zeros((6, 2)))
    assert np.array_equal(env.batch._slot_keys[0], keys[0])
    for seed in range(1, 6):
        env.reset(seed=seed)
        keys.append(env.batch._slot_keys[0].copy())
    assert all(sorted(k) == list(range(6)) for k in keys)
    assert len({tuple(k) for k in keys}) > 1


@pytest.mark.parametrize("keys, match", [
    ({"n_agents_choices": [2, 9]}, "n_agents_choices: every count must be an integer between 1 and n_agents=8"),
    ({"n_agents_choices": [0]}, "n_agents_choices"),
    ({"slot_order": "random"}, "slot_order: 'random' is not one of"),
    ({"slot_order": "shuffled", "max_neighbours": 7}, "slot_order: rows of max_neighbours are nearest first"),
])
def test_bad_keys_name_themselves(keys, match):
    with pytest.raises(ValueError, match=match):
        load_scenario("random", n_agents=8, n_max=8, **keys)


def test_an_evaluation_cell_holds_its_robot_count():
    """``gbsrl evaluate --n-agents 4`` on a varying-N run meets 4 robots in every trial."""
    from gbsrl_sb3.run.evaluate import _cell_overrides

    base = load_scenario("suite_varn")
    cell = load_scenario("suite_varn", **_cell_overrides(base, False, 4, None, "suite_varn"))
    sampler = WorldSampler(cell)
    rng = np.random.default_rng(0)
    assert {len(w.starts) for w in (sampler.draw(rng) for _ in range(60))} == {4}


# --- what the training stack does with absent rows -------------------------------------------------


@pytest.mark.parametrize("liveness", ["escape", "none"])
def test_the_screen_passes_absent_rows_through_unpenalised(liveness):
    """An absent row holds no scan: the screen leaves its action alone, never counts it, takes no
    penalty from its reward; the present rows are screened as before."""
    from gbsrl_sb3.run.build import build_vec_env
    from gbsrl_sb3.run.config import load_config

    cfg = load_config("zoo/ours_varn.yml", [f"screen.liveness={liveness}"])
    venv, _ = build_vec_env(cfg, 3, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    counted = 0
    for _ in range(200):
        absent = info_flags(venv._infos, "absent")
        actions = rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32)
        venv.step_async(actions)
        assert not venv.last_intervened[absent].any() and np.isinf(venv.last_h[absent]).all()
        assert not venv.last_escape[absent].any()
        _, rewards, _, infos = venv.step_wait()
        assert all(info["cblf_penalty"] == 0.0 for info, a in zip(infos, absent) if a)
        assert not rewards[absent].any()
        counted += int((~absent).sum())
    assert venv.n_steps == counted and venv.n_interventions > 0


def test_mappo_starts_with_the_absent_rows_of_the_first_episodes_inactive():
    from gbsrl_sb3.run.build import build_vec_env, make_model
    from gbsrl_sb3.run.config import load_config

    cfg = load_config("zoo/ours_varn.yml", ["hyperparams.n_steps=8", "hyperparams.batch_size=64"])
    venv, probe = build_vec_env(cfg, 2, seed=3)
    model = make_model(cfg, __import__("gbsrl_sb3.algos.ppo", fromlist=["MAPPO"]).MAPPO, venv, probe)
    model._setup_learn(64)
    assert np.array_equal(model._last_active, (~info_flags(venv.reset_infos, "absent")).astype(np.float32))
    assert (model._last_active == 0).any()


def test_off_policy_algorithms_refuse_varying_n_and_slot_orders():
    from gbsrl_sb3.run.config import load_config

    with pytest.raises(ValueError, match="n_agents_choices: \\[\\] and slot_order: index"):
        load_config("zoo/matd3.yml", ["env.scenario=suite_varn", "env.n_agents=8"])
    with pytest.raises(ValueError, match="slot_order: index"):
        load_config("zoo/masac.yml", ["env.slot_order=distance"])


def test_a_component_lists_its_counts_only_where_the_mixture_draws(tmp_path):
    """A mixture that draws no N gives every component n_agents robots, even one whose own file lists counts."""
    comp = tmp_path / "few.yaml"
    comp.write_text("name: few\nlayout: random\nn_agents: 4\nn_agents_choices: [2]\n")
    mix = tmp_path / "mix.yaml"
    mix.write_text(f"name: mix\nlayout: mixture\nn_agents: 4\nmixture:\n  - {{scenario: {comp}}}\n")
    env = CoopNavVectorEnv(str(mix), n_worlds=2)
    env.reset(seed=0)
    assert not env.batch.varying and env.batch.present.all()


def test_an_evaluation_reads_rows_in_the_training_slot_order_and_records_the_rule(tmp_path):
    """A run trained on nearest-first rows meets nearest-first rows on any scenario; a world grown by
    a rule says so in every row (rule, t_max, max_neighbours)."""
    import shutil

    from gbsrl_sb3.run.evaluate import evaluate_run, trained_slot_order
    from gbsrl_sb3.store.rundir import read_csv

    train = load_scenario("suite_varn")
    assert trained_slot_order(train, {}) == {"slot_order": "distance"}
    assert trained_slot_order(load_scenario("suite"), {}) == {}
    run = tmp_path / "ours"
    shutil.copytree("results/runs/ours/seed0", run, ignore=shutil.ignore_patterns("eval*", "monitor.csv", "progress*"))
    evaluate_run(run, episodes=2, arrivals=[1.0], n_agents=[4, 12], scenario="random", zero_shot_rule="task")
    rows = read_csv(run / "eval_random.csv")
    assert [(r["n_agents"], r["rule"], r["max_neighbours"]) for r in rows] == [("4", "", ""), ("12", "task", "7")]
    assert rows[0]["t_max"] == "400"
    with pytest.raises(ValueError, match="--zero-shot-rule: 'tile' is not one of"):
        evaluate_run(run, episodes=1, arrivals=[1.0], zero_shot_rule="tile")
