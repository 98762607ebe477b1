"""The exported controller on a robot: observation rows -> executed (v, w). No torch, no SB3.

numpy, onnxruntime and the numpy screen (:mod:`gbsrl_sb3.safety.cblf`) only::

    from gbsrl_sb3.export.runtime import Controller

    controller = Controller.load("controller.onnx")   # reads controller.onnx.json beside it
    cmd = controller.act(row)                          # one robot's row [obs_dim], or a batch [B, obs_dim]
    robot.send(cmd.v, cmd.w)                           # m/s, rad/s; cmd.intervened: the screen chose

:meth:`Controller.act` does what the built-in evaluation's controller
(:func:`gbsrl_sb3.run.build.make_controller`) and the env do, step for step: the ONNX actor gives
the action ``model.predict(row, deterministic=True)`` would; with a screen, the ego's scan is
read from the row and the action screened (``screen_rows``: safe rows keep their action
bitwise, the others get ``from_unicycle(v*, w*)``); the executed action is mapped to (v, w) by
the robot's action map, as the env does. So (v, w) is what the simulated robot would execute.

A screen with the liveness layer (``liveness: escape``, the zoo's default) keeps state from step
to step: the controller holds each robot's (:class:`gbsrl_sb3.safety.liveness.SlotLiveness`, the
evaluation controller's own), by the ``index`` given to :meth:`Controller.act` (default: the row's
position); call :meth:`Controller.reset` when a robot's episode starts.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from gbsrl_sb3.export.sidecar import Sidecar, read_sidecar, sidecar_path
from gbsrl_sb3.safety.cblf import CBLFConfig, screen_rows
from gbsrl_sb3.safety.liveness import SlotLiveness


class Command(NamedTuple):
    """The executed command of one row (0-d values) or of a batch (``[B]``, ``[B, 2]``)."""

    v: np.ndarray
    """linear velocity, m/s (float64)"""
    w: np.ndarray
    """angular velocity, rad/s (float64)"""
    intervened: np.ndarray | None
    """the screen replaced the policy's action (bool); None for a controller without screen"""
    action: np.ndarray
    """the executed action in the env's normalised action space (float32), what a simulated env is given"""


def _onnxruntime() -> Any:
    try:
        import onnxruntime
    except ImportError as err:
        raise ImportError(f"gbsrl_sb3.export.runtime needs onnxruntime ({err}); pip install onnxruntime "
                          "(or 'gbsrl-sb3[export]')") from None
    return onnxruntime


class Controller:
    """An exported controller: the ONNX actor, then the screen when the export has one.

    Build it with :meth:`load`.

    :param session: an onnxruntime ``InferenceSession`` of the actor
    :param sidecar: the contents of its ``.json``
    :param name: the file, for messages
    """

    def __init__(self, session: Any, sidecar: Sidecar, name: str = "controller") -> None:
        self.session, self.sidecar, self.name = session, sidecar, name
        self._input, self._output = sidecar.onnx["input"], sidecar.onnx["output"]
        screen = sidecar.screen
        self.liveness = SlotLiveness(screen) if screen is not None and screen.liveness == "escape" else None
        """The liveness state of every robot seen (a screen with ``liveness="escape"``), else None."""

    @classmethod
    def load(cls, path: str | Path, threads: int | None = None) -> Controller:
        """Load ``controller.onnx`` and ``controller.onnx.json`` (either path may be given).

        :param path: the ``.onnx`` file written by ``gbsrl export`` (or its ``.json``)
        :param threads: onnxruntime's intra-op threads (None: its default; 1 on a busy robot computer)
        :return: the controller
        :raises FileNotFoundError: a file is missing
        :raises ValueError: the sidecar is not valid, or it does not belong to this ``.onnx``
        """
        path = Path(path)
        if path.name.endswith(".onnx.json"):
            path = path.with_name(path.name[: -len(".json")])
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file; write it with `gbsrl export RUN -o {path}`")
        sidecar = read_sidecar(sidecar_path(path))
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != sidecar.onnx["sha256"]:
            raise ValueError(f"{sidecar_path(path)}: was written for another .onnx file (SHA-256 differs from {path}); "
                             "export both files again")
        ort = _onnxruntime()
        options = ort.SessionOptions()
        if threads is not None:
            if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
                raise ValueError(f"Controller.load: threads must be an integer >= 1 or None, got {threads!r}")
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        session = ort.InferenceSession(data, sess_options=options, providers=["CPUExecutionProvider"])
        return cls(session, sidecar, str(path))

    # --- what it is -----------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        """Width of an observation row."""
        return self.sidecar.obs_dim

    @property
    def screen_config(self) -> CBLFConfig | None:
        """The screen's settings, or None for a controller without screen."""
        return self.sidecar.screen

    def __repr__(self) -> str:
        s = self.sidecar
        screened = "no screen" if s.screen is None else f"screen r_safe={s.screen.r_safe:g} horizon={s.screen.horizon_steps}"
        return f"Controller({self.name}: n_max={s.n_max}, n_beams={s.n_beams}, obs_dim={s.obs_dim}, {screened})"

    # --- acting ---------------------------------------------------------------------------
    def _rows(self, obs: Any) -> tuple[np.ndarray, bool]:
        """``[B, obs_dim]`` float32 rows (C-contiguous) and whether one row was given."""
        rows = np.asarray(obs, dtype=np.float32)
        single = rows.ndim == 1
        if single:
            rows = rows[None]
        if rows.ndim != 2 or rows.shape[1] != self.obs_dim:
            s = self.sidecar
            raise ValueError(f"{self.name}: observation of shape {np.shape(obs)}; expected one row [{s.obs_dim}] or a "
                             f"batch [B, {s.obs_dim}] (ObsLayout n_max={s.n_max}, n_beams={s.n_beams}; a world with "
                             f"N <= {s.n_max} robots pads its rows with zeros)")
        return np.ascontiguousarray(rows), single

    def policy_actions(self, obs: Any) -> np.ndarray:
        """The actor's actions, before the screen: ``model.predict(obs, deterministic=True)[0]``.

        :param obs: one row ``[obs_dim]`` or a batch ``[B, obs_dim]``
        :return: ``[2]`` or ``[B, 2]`` float32
        """
        rows, single = self._rows(obs)
        actions = self.session.run([self._output], {self._input: rows})[0]
        return actions[0] if single else actions

    def reset(self, index: Any = None) -> None:
        """Start the liveness state of these robots afresh (a new episode); None: every robot.
        Nothing to do for a screen without the liveness layer.

        :param index: the robots' indices, as given to :meth:`act`
        """
        if self.liveness is not None:
            self.liveness.reset(index)

    def act(self, obs: Any, index: Any = None) -> Command:
        """The executed command of observation rows: actor, screen (if any), action map.

        :param obs: one row ``[obs_dim]`` or a batch ``[B, obs_dim]`` (cast to float32)
        :param index: ``[B]`` each row's robot, for the liveness state (default: the row's position)
        :return: :class:`Command` with 0-d values for one row, ``[B]`` (``action``: ``[B, 2]``) for a batch
        """
        rows, single = self._rows(obs)
        actions = self.session.run([self._output], {self._input: rows})[0]  # [B, 2] float32
        s, intervened = self.sidecar, None
        if s.screen is not None:  # the evaluation controller's screen, step for step
            scan = np.asarray(s.scan.ranges(rows), dtype=np.float64)
            to_u, from_u = s.action_map.to_unicycle, s.action_map.from_unicycle
            if self.liveness is None:
                actions, intervened, _ = screen_rows(actions, scan, s.screen, to_u, from_u)
            else:
                actions, intervened, _, _ = self.liveness.step(
                    actions, lambda nominal, turn: screen_rows(nominal, scan, s.screen, to_u, from_u, turn), to_u, from_u,
                    None if index is None else np.atleast_1d(index), scans=lambda k: scan[k])
        v, w = s.action_map.to_unicycle(actions)  # [B] each, what the env executes
        if single:
            return Command(v[0], w[0], None if intervened is None else intervened[0], actions[0])
        return Command(v, w, intervened, actions)

    __call__ = act
