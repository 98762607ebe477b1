"""``gbsrl export`` and the torch-free runtime (gbsrl_sb3.export): the ONNX actor against
``model.predict``, the runtime's executed (v, w) and screen decisions against the built-in
controller (gbsrl_sb3.run.build.make_controller), on a few thousand real observation rows of
worlds with N = 2, 4 and 8 robots (n_max = 8: heavy padding, some, none)."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch as th

from gbsrl_sb3 import cli
from gbsrl_sb3.export import exporter
from gbsrl_sb3.export.actor import DeterministicActor
from gbsrl_sb3.export.exporter import ExportError, export_run
from gbsrl_sb3.export.runtime import Controller
from gbsrl_sb3.export.sidecar import sidecar_path
from gbsrl_sb3.run.build import load_trained, make_controller, make_env_fn
from gbsrl_sb3.run.config import screen_config

pytest.importorskip("onnxruntime")
th.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "results" / "runs"
COUNTS = {2: 240, 4: 240, 8: 150}
"""Robot count -> env steps of the row collection (2 x 240 x 2 + 4 x 240 + 8 x 150 = 3120 rows)."""
TOL = 1e-5


@pytest.fixture(scope="module")
def ours():
    """The paper's run (MAPPO, attention actor, screened): its config and model."""
    return load_trained(RUNS / "ours" / "seed0")


@pytest.fixture(scope="module")
def rows(ours) -> np.ndarray:
    """``[R, obs_dim]`` rows met by the screened ``ours`` controller, N = 2 (two worlds), 4 and 8."""
    cfg, model = ours
    out = []
    for n, steps in COUNTS.items():
        worlds = [make_env_fn(cfg, n_agents=n)() for _ in range(2 if n == 2 else 1)]
        act = make_controller(model, cfg, worlds[0])
        obs = [w.reset(seed=100 * n + k)[0] for k, w in enumerate(worlds)]
        episodes = 0
        for _ in range(steps):
            for k, world in enumerate(worlds):
                if not world.agents:  # the episode ended: the next one
                    episodes += 1
                    obs[k] = world.reset(seed=10_000 + 100 * n + episodes)[0]
                r = np.stack(list(obs[k].values()))
                out.append(r)
                actions, _ = act(r)
                obs[k] = world.step(dict(zip(world.agents, actions)))[0]
    return np.concatenate(out)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, ours) -> dict[str, Path]:
    """``ours`` exported through the CLI, ``masac`` and ``matd3`` through :func:`export_run`."""
    folder = tmp_path_factory.mktemp("export")
    paths = {name: folder / name / "controller.onnx" for name in ("ours", "masac", "matd3")}
    cli.main(["export", str(RUNS / "ours" / "seed0"), "-o", str(paths["ours"])])
    for name in ("masac", "matd3"):
        result = export_run(RUNS / name / "seed0", paths[name])
        assert result.onnx == paths[name] and result.sidecar == sidecar_path(paths[name])
    return paths


def test_rows_cover_every_padding(rows, ours):
    layout = make_env_fn(ours[0])().layout
    present = layout.split(rows).present.sum(axis=1)
    assert sorted(set(present.astype(int).tolist())) == [2, 4, 8]
    assert len(rows) >= 3000


@pytest.mark.parametrize("name", ["ours", "masac"])
def test_onnx_actor_matches_predict(name, rows, exported):
    _, model = load_trained(RUNS / name / "seed0")
    want = model.predict(rows, deterministic=True)[0]
    got = Controller.load(exported[name]).policy_actions(rows)
    assert got.shape == want.shape == (len(rows), 2) and got.dtype == np.float32
    err = np.abs(got.astype(np.float64) - want).max()
    assert err <= TOL, f"{name}: |ONNX - predict| = {err:.3g}"


def test_matd3_actor_matches_predict_to_float32_rounding(rows, exported):
    """MATD3's MLP actor sums large terms that cancel (pre-tanh values up to 45): on rows of these
    worlds torch's own float32 ``predict`` is up to 1.8e-5 off the float64 value of the same network,
    and ``predict`` of one row and of a batch differ by up to 7e-6, so 1e-5 between two float32
    libraries does not always hold. The ONNX actor must be within 2e-5 of ``predict`` and of the
    float64 network."""
    _, model = load_trained(RUNS / "matd3" / "seed0")
    want = model.predict(rows, deterministic=True)[0].astype(np.float64)
    got = Controller.load(exported["matd3"]).policy_actions(rows).astype(np.float64)
    exact = DeterministicActor(copy.deepcopy(model.policy).double()).eval()
    with th.no_grad():
        ref = exact(th.as_tensor(rows, dtype=th.float64)).numpy()  # [R, 2] the network in float64
    assert np.abs(got - want).max() <= 2 * TOL
    assert np.abs(got - ref).max() <= 2 * TOL


def test_runtime_executes_what_the_builtin_controller_does(rows, ours, exported):
    cfg, model = ours
    world = make_env_fn(cfg)()
    actions, intervened = make_controller(model, cfg, world)(rows)  # policy, screen, executed action
    v, w = world.robot.to_unicycle(actions)  # what the env executes
    controller = Controller.load(exported["ours"])
    cmd = controller.act(rows)
    assert controller.screen_config == screen_config(cfg, world)
    assert cmd.intervened.dtype == bool and np.array_equal(cmd.intervened, intervened)
    assert 0 < intervened.sum() < len(rows), "the rows should hold screened and unscreened steps"
    assert np.abs(cmd.v - v).max() <= TOL and np.abs(cmd.w - w).max() <= TOL
    assert np.abs(cmd.action - actions).max() <= TOL


def test_runtime_keeps_the_liveness_state_of_the_builtin_controller(ours, exported):
    """The shipped ``ours`` screens with the liveness layer, which keeps state from step to step:
    through a door episode, where robots jam and escape, the runtime executes what the built-in
    controller does at every step, escapes included, and reset starts its robots afresh."""
    cfg, model = ours
    assert cfg.screen["liveness"] == "escape"
    world = make_env_fn(cfg, scenario="door", arrival_distance=1.0)()
    builtin, runtime = make_controller(model, cfg, world), Controller.load(exported["ours"])
    obs, _ = world.reset(seed=1_000_000)
    for _ in range(300):
        r = np.stack(list(obs.values()))
        actions, intervened = builtin(r)
        cmd = runtime.act(r)
        assert np.array_equal(cmd.intervened, intervened) and np.abs(cmd.action - actions).max() <= TOL
        obs = world.step(dict(zip(world.agents, actions)))[0]
        if not world.agents:
            break
    assert runtime.liveness.n_escapes == builtin.liveness.n_escapes > 0
    runtime.reset()
    assert not runtime.liveness.state.escaping.any() and not runtime.liveness.state.pose.any()


def test_runtime_without_screen_executes_the_policy(rows, exported):
    cfg, model = load_trained(RUNS / "masac" / "seed0")
    assert cfg.screen is None
    v, w = make_env_fn(cfg)().robot.to_unicycle(model.predict(rows, deterministic=True)[0])
    cmd = Controller.load(exported["masac"]).act(rows)
    assert cmd.intervened is None
    assert np.abs(cmd.v - v).max() <= TOL and np.abs(cmd.w - w).max() <= TOL


def test_one_row_and_a_batch(rows, exported):
    controller = Controller.load(exported["ours"], threads=1)
    batch = controller.act(rows[:64])
    for i in (0, 17, 63):
        one = controller.act(rows[i])
        assert np.shape(one.v) == np.shape(one.w) == np.shape(one.intervened) == () and one.action.shape == (2,)
        assert bool(one.intervened) == bool(batch.intervened[i])
        assert abs(one.v - batch.v[i]) <= 1e-6 and abs(one.w - batch.w[i]) <= 1e-6
    assert controller.policy_actions(rows[3]).shape == (2,)
    assert batch.v.shape == batch.w.shape == (64,) and batch.action.shape == (64, 2)


def test_runtime_loads_no_torch_and_no_sb3(tmp_path, rows, exported):
    """A subprocess in which torch, SB3, gymnasium and the envs cannot be imported loads the export
    and acts: the same commands as in this process."""
    np.save(tmp_path / "rows.npy", rows[:500])
    code = textwrap.dedent(f"""
        import importlib.abc, sys
        BLOCKED = ("torch", "stable_baselines3", "gymnasium", "envs")

        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"blocked: {{name}}")
                return None

        sys.meta_path.insert(0, Block())
        try:
            import torch  # noqa: F401
        except ImportError:
            pass
        else:
            raise SystemExit("the blocker does not block")
        import numpy as np
        from gbsrl_sb3.export.runtime import Controller

        cmd = Controller.load({str(exported["ours"])!r}).act(np.load({str(tmp_path / "rows.npy")!r}))
        np.save({str(tmp_path / "out.npy")!r}, np.stack([cmd.v, cmd.w, cmd.intervened]))
        print(sorted({{m.split(".")[0] for m in sys.modules}} & set(BLOCKED)))
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    cmd = Controller.load(exported["ours"]).act(rows[:500])
    assert np.array_equal(np.load(tmp_path / "out.npy"), np.stack([cmd.v, cmd.w, cmd.intervened]))


def test_sidecar_describes_the_run(exported):
    data = json.loads(sidecar_path(exported["ours"]).read_text())
    assert data["format_version"] == 1 and data["layout"] == {"n_max": 8, "n_beams": 36, "obs_dim": 456, "action_dim": 2}
    assert data["screen"]["horizon_steps"] == 5 and data["source"]["config"] == "ours"
    assert data["action_map"] == {"kind": "affine", "low": [0.0, -2.84], "high": [0.22, 2.84]}
    assert json.loads(sidecar_path(exported["matd3"]).read_text())["screen"] is None


# --- errors ---------------------------------------------------------------------------------
def test_export_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such run dir"):
        export_run(tmp_path / "nope", tmp_path / "c.onnx")
    with pytest.raises(FileNotFoundError, match=r"no config\.yml"):
        export_run(tmp_path, tmp_path / "c.onnx")
    with pytest.raises(ValueError, match=r"must be a \.onnx file"):
        export_run(RUNS / "ours" / "seed0", tmp_path / "c.pt")
    with pytest.raises(SystemExit, match=r"gbsrl export: .*no such run dir"):
        cli.main(["export", str(tmp_path / "nope"), "-o", str(tmp_path / "c.onnx")])
    assert not list(tmp_path.iterdir())


def test_a_failed_self_check_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(exporter, "parity_error", lambda *args: 1.0)
    with pytest.raises(ExportError, match="nothing written"):
        export_run(RUNS / "matd3" / "seed0", tmp_path / "c.onnx")
    assert not list(tmp_path.iterdir())


def test_runtime_errors_name_the_problem(tmp_path, exported, rows):
    controller = Controller.load(exported["ours"])
    with pytest.raises(ValueError, match=r"expected one row \[456\] or a batch \[B, 456\]"):
        controller.act(rows[:4, :-1])
    with pytest.raises(ValueError, match=r"shape \(2, 4, 456\)"):
        controller.act(rows[:8].reshape(2, 4, -1))
    with pytest.raises(FileNotFoundError, match="no such file"):
        Controller.load(tmp_path / "missing.onnx")
    copy_ = tmp_path / "c.onnx"
    copy_.write_bytes(exported["ours"].read_bytes())
    with pytest.raises(FileNotFoundError, match=r"c\.onnx\.json: no such file"):
        Controller.load(copy_)
    data = json.loads(sidecar_path(exported["ours"]).read_text())
    sidecar_path(copy_).write_text(json.dumps({**data, "format_version": 99}))
    with pytest.raises(ValueError, match="format_version 99 is not supported"):
        Controller.load(copy_)
    sidecar_path(copy_).write_text(json.dumps(data))
    assert Controller.load(sidecar_path(copy_)).obs_dim == 456  # the .json path works too
    sidecar_path(copy_).write_text(sidecar_path(exported["masac"]).read_text().replace("controller.onnx", "c.onnx"))
    with pytest.raises(ValueError, match=r"written for another \.onnx file"):
        Controller.load(copy_)
    sidecar_path(copy_).write_text(json.dumps({**data, "screen": {**data["screen"], "r_saf": 0.3}}))
    with pytest.raises(ValueError, match=r"unknown CBLFConfig field\(s\) \['r_saf'\]"):
        Controller.load(copy_)
