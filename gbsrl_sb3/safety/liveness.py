"""A way out of deadlocks for the screen (``CBLFConfig.liveness = "escape"``): the per-row state
that the wrappers keep, around the screen's pure function.

The screen alone (:func:`gbsrl_sb3.safety.cblf.screen`) answers each step on its own. In a jam
that is not enough: robots whose policy asks, every step, for full speed into a blocked
direction are stopped every step, and the fallback's turn toward the most open beam flips side
as the robot turns (issue 27). :class:`Liveness` remembers, per row:

Stall
    A row is *stalled* when the screen changed its action on ``stall_steps`` steps in a row
    while it moved less than ``stall_distance`` from where that run of steps began (dead
    reckoning of the executed actions along the arcs of eq. 7: the screen sees no pose). With
    ``stall_count="since_progress"`` the screened steps need not be in a row: ``stall_steps`` of
    them since the row last moved ``stall_distance`` make a stall, so a robot that the policy
    turns one way and the screen turns back, step after step, stalls too.

Escape
    A stalled row holds an *escape* for ``escape_steps`` steps, whatever the policy asks:

    * its nominal action becomes ``(escape_speed v_max, w)``, with ``w`` turning toward the
      heading ``escape_angle`` to the ``escape_side`` of the one it had at the stall (the
      screen's own alignment, ``w = 2 error / Delta T``, at most ``escape_turn``);
    * the fallback, where nothing is feasible, turns in place toward ``escape_side`` at
      ``escape_turn``, every step the same way.

    Every robot clears to the same side (the right, by default): two robots face to face veer
    apart, several round one centre circle it the same way, one facing a robot in a one-lane
    corridor turns round (the side it turns is fixed, so it does not chatter) and leaves. The
    escape is dropped after ``escape_steps`` only (hysteresis), then the policy acts again and a
    new stall needs ``stall_steps`` more screened steps.

    With ``escape_side="open"`` the side is chosen once per escape, from the scan at the stall
    (:meth:`~gbsrl_sb3.safety.config.CBLFConfig.escape_signs`): the left where the left half of the
    scan is clearly more open than the right (a robot pushed against a wall beside a doorway turns
    toward the doorway, not along the wall away from it), else the right. It is held for the whole
    escape, so it does not chatter either.

The screen's own part of the mode is in :func:`gbsrl_sb3.safety.cblf.screen`: the escape
candidates (``escape_speeds`` along every beam), which an escaping row tries before its fallback
(with ``stop_last``, the default, every row does), and the fallback's per-row ``turn``.

Nothing here executes an action. The escape is a nominal action that the same screen checks:
the executed one is still the escape when verified, the nearest feasible candidate of eq. (9) or
escape candidate, or the fallback (a stop that turns in place, which keeps the footprint where
it is). So the liveness layer cannot cause a collision the screen would not: the guarantee of
:mod:`gbsrl_sb3.safety.cblf` holds step by step, and a step it cannot verify is reported as
before (``cblf_unverified``). It never asks for a negative speed (``escape_speed > 0``): the
robot is never sent backwards into the LiDAR's blind cone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gbsrl_sb3.safety.config import CBLFConfig


class Liveness:
    """The liveness state of ``rows`` screened rows (see the module docstring).

    Per step, :meth:`plan` turns the policy's (v, w) into the nominal action the screen is given
    and the fallback turn it uses, and :meth:`update` reads what was executed. :meth:`reset` starts
    rows afresh (a world that reset: SB3's ``dones``).

    :param config: the screen's settings; its ``liveness`` must be ``"escape"``
    :param rows: the number of rows (robots) screened together
    """

    def __init__(self, config: CBLFConfig, rows: int) -> None:
        if config.liveness != "escape":
            raise ValueError(f"Liveness: the config's liveness is {config.liveness!r}; it takes 'escape'")
        self.config = config
        self.pose = np.zeros((rows, 3))
        """``[rows, 3]`` dead-reckoned pose (x, y, theta) of every row since its reset, from the executed actions."""
        self.anchor = np.zeros((rows, 2))
        """``[rows, 2]`` where the current run of screened steps began."""
        self.count = np.zeros(rows, dtype=np.int64)
        """``[rows]`` screened steps in a row without progress."""
        self.hold = np.zeros(rows, dtype=np.int64)
        """``[rows]`` escape steps left (0: the policy acts)."""
        self.target = np.zeros(rows)
        """``[rows]`` heading the escape turns toward (dead-reckoned frame)."""
        self.sign = np.zeros(rows)
        """``[rows]`` the side of the escape held: -1 right, +1 left (0: none held yet)."""
        self.n_escapes = 0
        """Escapes begun since construction."""

    STATE = ("pose", "anchor", "count", "hold", "target", "sign")
    """The per-row state arrays (what :meth:`reset` clears and :meth:`resized` carries over)."""

    def resized(self, rows: int) -> Liveness:
        """A state of ``rows`` rows that keeps this one's rows (and escape count); new rows start afresh.

        :param rows: the number of rows, at least this state's
        """
        if rows < self.rows:
            raise ValueError(f"Liveness.resized: {rows} rows would drop some of this state's {self.rows}")
        grown = Liveness(self.config, rows)
        for name in self.STATE:
            getattr(grown, name)[: self.rows] = getattr(self, name)
        grown.n_escapes = self.n_escapes
        return grown

    @property
    def rows(self) -> int:
        """The number of rows."""
        return len(self.hold)

    @property
    def escaping(self) -> np.ndarray:
        """``[rows]`` the rows that hold an escape at the next step."""
        return self.hold > 0

    def reset(self, rows: Any = None) -> None:
        """Start rows afresh: no stall, no escape, the dead reckoning at the origin.

        :param rows: a ``[rows]`` bool mask or indices; None: every row
        """
        sel = slice(None) if rows is None else rows
        for name in self.STATE:
            getattr(self, name)[sel] = 0

    def plan(self, v: np.ndarray, w: np.ndarray, rows: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The nominal actions the screen checks and the fallback's turn, for the policy's (v, w).

        :param v: ``[R]`` the policy's linear velocities
        :param w: ``[R]`` its angular velocities
        :param rows: ``[R]`` the rows they belong to (indices); None: every row, in order
        :return: ``(v, w, turn, escaping)``, each ``[R]``: the policy's action where no escape
            is held, the escape's where one is; the fallback's turn (NaN: the config's rule); and
            which rows escape
        """
        c = self.config
        sel = np.arange(self.rows) if rows is None else np.asarray(rows, dtype=np.int64)
        esc = self.hold[sel] > 0
        v = np.array(v, dtype=np.float64, copy=True).reshape(sel.size)
        w = np.array(w, dtype=np.float64, copy=True).reshape(sel.size)
        turn = np.full(sel.size, np.nan)
        if esc.any():
            at = sel[esc]
            error = np.mod(self.target[at] - self.pose[at, 2] + np.pi, 2 * np.pi) - np.pi  # [E] in [-pi, pi)
            v[esc] = min(max(c.escape_speed * c.v_max, c.v_min), c.v_max)
            w[esc] = np.clip(2.0 * error / c.horizon, -c.escape_turn, c.escape_turn)
            turn[esc] = self.sign[at] * c.escape_turn
        return v, w, turn, esc

    def update(self, v: np.ndarray, w: np.ndarray, intervened: np.ndarray, escaping: np.ndarray,
               rows: Any = None, scans: Any = None) -> np.ndarray:
        """Read one step's executed actions: dead reckoning, the escapes' countdown, new stalls.

        :param v: ``[R]`` executed linear velocities
        :param w: ``[R]`` executed angular velocities
        :param intervened: ``[R]`` the screen changed the row's action (escaping rows count)
        :param escaping: ``[R]`` the rows that held an escape at this step (from :meth:`plan`)
        :param rows: ``[R]`` the rows they belong to (indices, as given to :meth:`plan`); None: every row
        :param scans: ``scans(k) -> [len(k), n_beams]``, the scans (metres) of the rows at positions
            ``k`` of this call, this step's, read only when one stalls with ``escape_side="open"``
        :return: ``[R]`` the rows that stalled at this step (they escape from the next one)
        """
        c = self.config
        sel = slice(None) if rows is None else np.asarray(rows, dtype=np.int64)  # a slice: views, no copies
        pose, anchor, count = self.pose[sel], self.anchor[sel], self.count[sel]
        n = len(count)
        v = np.asarray(v, dtype=np.float64).reshape(n)
        w = np.asarray(w, dtype=np.float64).reshape(n)
        escaping = np.asarray(escaping, dtype=bool).reshape(n)
        run = np.asarray(intervened, dtype=bool).reshape(n) & ~escaping  # [R] screened while the policy acts
        x0, y0 = pose[:, 0].copy(), pose[:, 1].copy()
        half = (0.5 * c.dt) * w  # [R] the arc of eq. (7) over one step, in its chord form
        length = (c.dt * v) * np.sinc(half / np.pi)  # sin(half) / half
        heading = pose[:, 2] + half
        pose[:, 0] += length * np.cos(heading)
        pose[:, 1] += length * np.sin(heading)
        pose[:, 2] += 2.0 * half
        begin = run & (count == 0)
        anchor[begin, 0], anchor[begin, 1] = x0[begin], y0[begin]
        if c.stall_count == "in_a_row":
            count[~run] = 0
        count[run] += 1
        moved = np.hypot(pose[:, 0] - anchor[:, 0], pose[:, 1] - anchor[:, 1]) >= c.stall_distance  # [R] progress
        count[moved] = 0
        stalled = count >= c.stall_steps
        hold = self.hold[sel]
        hold[escaping] -= 1
        if stalled.any():
            hold[stalled] = c.escape_steps
            at = sel[stalled] if rows is not None else stalled
            if c.escape_side == "open":
                if scans is None:
                    raise ValueError("Liveness.update: escape_side='open' needs the stalled rows' scans (scans=)")
                sign = c.escape_signs(scans(np.flatnonzero(stalled)))
            else:
                sign = np.full(int(stalled.sum()), c.escape_sign)
            self.sign[at] = sign
            self.target[at] = pose[stalled, 2] + sign * c.escape_angle
            count[stalled] = 0
            self.n_escapes += int(stalled.sum())
        if rows is not None:  # fancy indexing gave copies: write them back
            self.pose[sel], self.anchor[sel], self.count[sel], self.hold[sel] = pose, anchor, count, hold
        return stalled


def screen_live(live: Liveness, actions: np.ndarray, screen_fn: Any, to_unicycle: Any, from_unicycle: Any,
                rows: Any = None, scans: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One screened step behind the liveness layer: the escaping rows' actions replaced by their
    escapes, all of them checked by the same screen, then the executed actions read back into
    the state. The wrappers and the evaluation's controller both step so.

    :param live: the liveness state
    :param actions: ``[R, ...]`` the policy's actions in the env's action space
    :param screen_fn: ``screen_fn(nominal actions, fallback turns) -> (executed, intervened [R], h [R])``
    :param to_unicycle: env action -> (v, w)
    :param from_unicycle: (v, w) -> env action
    :param rows: ``[R]`` the rows of ``live`` they belong to (indices); None: every row, in order
    :param scans: ``scans(k) -> [len(k), n_beams]`` the scans of the rows at positions ``k`` (for
        ``escape_side="open"``, :meth:`Liveness.update`)
    :return: ``(executed actions, intervened [R] (escaping rows included), h [R], escaping [R])``
    """
    v_n, w_n, turn, escaping = live.plan(*to_unicycle(actions), rows)
    nominal = actions
    if escaping.any():
        nominal = actions.copy()
        nominal[escaping] = np.asarray(from_unicycle(v_n[escaping], w_n[escaping]), dtype=actions.dtype)
    out, intervened, h = screen_fn(nominal, turn)
    intervened = intervened | escaping
    live.update(*to_unicycle(out), intervened, escaping, rows, scans)
    return out, intervened, h, escaping


class SlotLiveness:
    """The liveness state of a controller that is handed rows of any count: one :class:`Liveness`
    row per *slot* (the index a caller gives each robot), grown as slots appear, each started
    afresh by :meth:`reset` when its robot's episode starts. The evaluation's controller
    (:class:`gbsrl_sb3.run.build.Controller`) and the exported one
    (:class:`gbsrl_sb3.export.runtime.Controller`) both keep it, so they step alike.

    :param config: the screen's settings; its ``liveness`` must be ``"escape"``
    """

    def __init__(self, config: CBLFConfig) -> None:
        self.config = config
        self.state = Liveness(config, 0)
        """The state of every slot seen so far."""

    @property
    def n_escapes(self) -> int:
        """Escapes begun since construction, over every slot."""
        return self.state.n_escapes

    def reset(self, index: Any = None) -> None:
        """Start these slots afresh (a new episode); None: every slot.

        :param index: slot indices; slots not seen yet start afresh anyway
        """
        if index is None:
            self.state.reset()
        else:
            index = np.asarray(index, dtype=np.int64)
            self.state.reset(index[index < self.state.rows])

    def step(self, actions: np.ndarray, screen_fn: Any, to_unicycle: Any, from_unicycle: Any, index: Any = None,
             scans: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:func:`screen_live` of the rows at slots ``index`` (default ``0 .. R-1``), the state grown to hold them.

        :return: ``(executed actions, intervened [R], h [R], escaping [R])``
        """
        index = np.arange(len(actions)) if index is None else np.asarray(index, dtype=np.int64)
        slots = int(index.max()) + 1 if index.size else 0
        if self.state.rows < slots:
            self.state = self.state.resized(slots)
        return screen_live(self.state, actions, screen_fn, to_unicycle, from_unicycle, index, scans)


__all__ = ["Liveness", "SlotLiveness", "screen_live"]
