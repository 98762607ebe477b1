"""``gbsrl export``: a run dir's deterministic actor as ONNX, and what its screen needs beside it.

:func:`export_run` writes two files (the format: :mod:`gbsrl_sb3.export.sidecar`):

* ``controller.onnx``: :class:`~gbsrl_sb3.export.actor.DeterministicActor` traced by torch's
  TorchScript-based exporter (``torch.onnx.export(..., dynamo=False)``: no extra dependency),
  input ``obs`` ``[batch, obs_dim]`` float32 with a dynamic batch axis, output ``action``
  ``[batch, 2]``: what ``model.predict(obs, deterministic=True)`` returns. Rows of worlds with
  any N <= n_max robots have the same width (zero padding), so one file serves them all;
* ``controller.onnx.json``: the layout, the scan's place in a row, the robot's action -> (v, w)
  map, the screen's :class:`~gbsrl_sb3.safety.cblf.CBLFConfig` (null without a screen) and
  where it came from.

Before anything is written the export checks itself: the graph with ``onnx.checker``, the ONNX
actor against ``model.predict`` on observation rows of the run's env (N = 1, the training N and
n_max), the action map and the scan slice against the env's own (bitwise). Both files are written atomically, the ``.onnx``
first; the sidecar holds its SHA-256, so a pair that does not belong together is refused.
"""

from __future__ import annotations

import hashlib
import io
import json
import time
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from gbsrl_sb3.atomic import atomic_write
from gbsrl_sb3.export.sidecar import ActionMap, ScanSlice, Sidecar, sidecar_path
from gbsrl_sb3.run.build import load_trained, make_env_fn
from gbsrl_sb3.run.config import screen_config
from gbsrl_sb3.run.evaluate import resolve_checkpoint
from gbsrl_sb3.safety.adapter import ScreenAdapter
from gbsrl_sb3.store.rundir import META_FILE, MODEL_FILE

OPSET = 17
"""ONNX opset of the exported graph (onnxruntime >= 1.18 runs it)."""
PARITY_TOL = 1e-4
"""Largest |ONNX - predict| accepted by the self-check, in action units. torch and onnxruntime
round float32 differently (other summation orders): on the shipped runs they differ by up to
1e-6 (attention actor) and 1.5e-5 (the MADDPG / MATD3 MLP actors, whose ``predict`` is itself
1.8e-5 off the float64 value of the same network); a wrongly traced graph differs by far more."""
INPUT, OUTPUT = "obs", "action"
"""Names of the graph's input and output."""


class ExportError(RuntimeError):
    """The exported actor does not reproduce the model (the self-check failed)."""


class ExportResult(NamedTuple):
    """What :func:`export_run` wrote."""

    onnx: Path
    """the actor"""
    sidecar: Path
    """its ``.json``"""
    max_error: float
    """largest |ONNX - predict| over the self-check's rows"""
    rows_checked: int
    """number of observation rows of the self-check"""


def sample_rows(cfg: Any, counts: list[int], seeds: range = range(3)) -> np.ndarray:
    """Observation rows of a run's env: the first observation of worlds of N robots, for N in ``counts``.

    :param cfg: the run's :class:`~gbsrl_sb3.run.config.TrainConfig`
    :param counts: robot counts (each <= n_max)
    :param seeds: reset seeds of every N
    :return: ``[R, obs_dim]`` float32
    """
    rows = []
    for n in counts:
        world = make_env_fn(cfg, n_agents=int(n), n_agents_choices=[])()  # n robots in every sample
        for seed in seeds:
            obs, _ = world.reset(seed=int(seed))
            rows.append(np.stack(list(obs.values())))
    return np.concatenate(rows).astype(np.float32, copy=False)


def check_action_map(robot: Any) -> ActionMap:
    """The runtime's :class:`ActionMap` of an env's robot, checked bitwise against the robot's own
    ``to_unicycle`` / ``from_unicycle`` (inside and outside [-1, 1]^2).

    :param robot: the env's robot spec (``v_min`` .. ``w_max``, ``to_unicycle``, ``from_unicycle``)
    :raises ValueError: the robot maps actions in another way than the affine map the runtime knows
    """
    amap = ActionMap((float(robot.v_min), float(robot.w_min)), (float(robot.v_max), float(robot.w_max)))
    grid = np.linspace(-1.5, 1.5, 61, dtype=np.float32)
    actions = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)  # [A, 2]
    v, w = robot.to_unicycle(actions)
    ok = all(np.array_equal(np.asarray(a), b) for a, b in zip((v, w), amap.to_unicycle(actions)))
    back = robot.from_unicycle(v, w)
    ok = ok and np.array_equal(np.asarray(back), amap.from_unicycle(v, w))
    if not ok:
        raise ValueError(f"the run's robot ({type(robot).__name__}) does not map actions in [-1, 1]^2 affinely to "
                         f"[v_min, v_max] x [w_min, w_max] like envs.spec.RobotSpec; the runtime knows only that map")
    return amap


def check_scan_slice(world: Any, rows: np.ndarray) -> ScanSlice:
    """Where the ego's scan lies in a row (slot 0's LiDAR block, times R_max), checked bitwise
    against the screen adapter's ``scan_fn`` on ``rows``.

    :param world: one world of the run's env (``layout``, ``robot``, ``lidar``)
    :param rows: ``[R, obs_dim]`` observation rows
    """
    layout = world.layout
    lidar = layout.lidar_slice  # slot 0's node is the first of the nodes block, which starts the row
    scan = ScanSlice(int(lidar.start), int(lidar.stop), float(world.lidar.r_max))
    expected = ScreenAdapter.for_layout(layout, world.robot, world.lidar).scan_fn(rows, None)
    if not np.array_equal(scan.ranges(rows), expected):
        raise ExportError(f"the scan of {layout} is not row[{scan.start}:{scan.stop}] * {scan.scale}")
    return scan


def to_onnx(actor: Any, obs_dim: int, opset: int = OPSET) -> bytes:
    """Trace a :class:`~gbsrl_sb3.export.actor.DeterministicActor` into ONNX bytes (dynamic batch).

    :param actor: the module, in eval mode
    :param obs_dim: width of a row
    :param opset: ONNX opset
    """
    import torch as th

    buf = io.BytesIO()
    with warnings.catch_warnings():  # the legacy exporter's deprecation notice; shape checks traced as constants
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", th.jit.TracerWarning)
        with th.no_grad():
            th.onnx.export(actor, (th.zeros(2, obs_dim),), buf, dynamo=False, input_names=[INPUT],
                           output_names=[OUTPUT], dynamic_axes={INPUT: {0: "batch"}, OUTPUT: {0: "batch"}},
                           opset_version=opset, do_constant_folding=True)
    return buf.getvalue()


def _needs(err: ImportError) -> ImportError:
    return ImportError(f"gbsrl export: needs onnx and onnxruntime ({err}); pip install 'gbsrl-sb3[export]'")


def check_graph(data: bytes) -> None:
    """``onnx.checker.check_model`` on the exported bytes (a malformed graph raises ExportError)."""
    try:
        import onnx
    except ImportError as err:
        raise _needs(err) from None
    try:
        onnx.checker.check_model(onnx.load_model_from_string(data), full_check=True)
    except onnx.checker.ValidationError as err:
        raise ExportError(f"the exported graph is not valid ONNX: {err}") from None


def _onnxruntime() -> Any:
    try:
        import onnxruntime
    except ImportError as err:
        raise _needs(err) from None
    return onnxruntime


def parity_error(data: bytes, model: Any, rows: np.ndarray) -> float:
    """Largest |ONNX actor - ``model.predict(rows, deterministic=True)``| over ``rows``."""
    ort = _onnxruntime()
    session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    got = session.run([OUTPUT], {INPUT: rows})[0]
    want = model.predict(rows, deterministic=True)[0]
    if got.shape != want.shape:
        raise ExportError(f"the ONNX actor returns shape {got.shape}, model.predict {want.shape}")
    return float(np.abs(got.astype(np.float64) - want).max())


def _source(run_dir: Path, model_path: Path, cfg: Any, model: Any) -> dict[str, Any]:
    """Where an export came from (informative: the runtime does not read it)."""
    from importlib import metadata

    import stable_baselines3
    import torch

    from gbsrl_sb3.store.provenance import git_commit

    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    trained = None
    try:
        segments = json.loads((run_dir / META_FILE).read_text()).get("segments") or []
        trained = segments[-1].get("commit") if segments else None
    except (OSError, ValueError, AttributeError):
        pass
    return {"run_dir": str(run_dir), "model": model_path.name if model_path.parent == run_dir else str(model_path),
            "config": cfg.name, "algo": cfg.algo, "policy": cfg.policy, "timesteps": int(model.num_timesteps),
            "trained_commit": trained, "export_commit": git_commit(), "exported": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__,
                         "onnx": version("onnx"), "onnxruntime": version("onnxruntime"), "numpy": np.__version__}}


def export_run(run_dir: str | Path, output: str | Path, checkpoint: str | int | None = None, opset: int = OPSET,
               verify: bool = True, trust: bool = False) -> ExportResult:
    """Export a trained run's deterministic controller: ``output`` (ONNX) and ``output + ".json"``.

    :param run_dir: a dir written by ``gbsrl train``
    :param output: the ONNX file to write, ``*.onnx``; its folder is created
    :param checkpoint: export this checkpoint instead of the final model (a timestep count or a
        model file, as for ``gbsrl evaluate --checkpoint``)
    :param opset: ONNX opset
    :param verify: check the ONNX actor against ``model.predict`` before writing (needs onnxruntime)
    :param trust: let SB3 unpickle what the model file holds beyond what ``config.yml`` rebuilds
        (:func:`gbsrl_sb3.run.build.load_model`); only for a file you made yourself
    :return: the files written and the self-check's largest error
    :raises FileNotFoundError: no such run dir, or it holds no finished run
    :raises ValueError: ``output`` does not end in ``.onnx``; the env's robot has an unknown action map
    :raises TypeError: the run's policy cannot be exported (see :mod:`gbsrl_sb3.export.actor`)
    :raises ExportError: the ONNX actor does not reproduce ``model.predict``
    """
    from gbsrl_sb3.export.actor import DeterministicActor

    run_dir, output = Path(run_dir), Path(output)
    if output.suffix != ".onnx":
        raise ValueError(f"-o/--output: {output}: must be a .onnx file (the sidecar {output}.json is written beside it)")
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run dir (a dir written by `gbsrl train`, e.g. results/runs/ours/seed0)")
    model_path = resolve_checkpoint(run_dir, checkpoint) if checkpoint is not None else run_dir / MODEL_FILE
    cfg, model = load_trained(run_dir, model_path, trust)
    world = make_env_fn(cfg)()
    layout = world.layout
    obs_dim = int(model.observation_space.shape[0])
    if obs_dim != layout.size:
        raise ValueError(f"{run_dir}: the model reads rows of {obs_dim} values, its env {layout} writes {layout.size}")
    n_train = int(world.config.n_agents)
    rows = sample_rows(cfg, sorted({1, n_train, layout.n_max}))
    amap, scan = check_action_map(world.robot), check_scan_slice(world, rows)
    actor = DeterministicActor(model.policy).eval()
    data = to_onnx(actor, obs_dim, opset)
    check_graph(data)
    error = parity_error(data, model, rows) if verify else float("nan")
    if error > PARITY_TOL:
        raise ExportError(f"{run_dir}: the ONNX actor differs from model.predict by {error:.3g} (> {PARITY_TOL:g}); "
                          "nothing written")
    sidecar = Sidecar(
        onnx={"file": output.name, "sha256": hashlib.sha256(data).hexdigest(), "input": INPUT, "output": OUTPUT,
              "opset": opset},
        n_max=layout.n_max, n_beams=layout.n_beams, obs_dim=obs_dim, action_dim=actor.action_dim, dt=float(world.dt),
        scan=scan, action_map=amap, screen=screen_config(cfg, world), source=_source(run_dir, model_path, cfg, model),
    )
    atomic_write(output, data, "wb")
    side = atomic_write(sidecar_path(output), sidecar.dumps())
    return ExportResult(output, side, error, len(rows))
