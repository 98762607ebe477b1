"""The observation layout: the contract between any env and the graph policies.

Every agent's observation is one flat ``float32`` row (so SuperSuit and SB3 handle it
unchanged) built *ego-first* over ``n_max`` slots: slot 0 is the agent itself, slots
``1 .. n-1`` are the other agents, slots ``n .. n_max-1`` are zero padding.

A row is the concatenation of five blocks (six for nearest rows, below)::

    nodes     [n_max, node_dim]   per slot: LiDAR ranges / R_max (n_beams), own state
                                  (x, y, theta, v, w) and relative goal (dx_g, dy_g, dtheta_g)
                                  in that robot's frame: the 44-d node h_i of sec. IV-D
    poses     [n_max, 3]          E_ij = (dx_ij, dy_ij, dtheta_ij): slot j in the ego's frame
                                  (E_ii = 0), the value input of the actor, sec. IV-C
    comm      [n_max]             M_i of eq. (9) as 0/1: slot j within R_c of the ego
                                  (the ego itself is always 1, padding 0)
    present   [n_max]             1 for a real agent, 0 for padding
    adjacency [n_max, n_max]      the R_c topology among present slots, self-loops included,
                                  for the centralised critic

Masks follow one convention everywhere: 1 / True means connected (attend).
The env builds rows with :meth:`ObsLayout.build`; policies slice them with
:meth:`ObsLayout.split`, which works on numpy arrays and torch tensors alike.

*Nearest rows* (``nearest=True``, the env's ``max_neighbours: K`` with ``n_max = K + 1``) have
the same blocks, but slot 0 is the ego and slots ``1 .. K`` its K nearest robots within R_c (by
distance, ties by index), then padding; the adjacency is the R_c topology among those slots. A
row's size is then independent of the number of robots N. The slots are no longer the world's
robots in robot order, so one row cannot hold a whole world; a sixth block says who they are::

    robots    [n_max]             the robot in each slot, as its index in the world + 1 (0: padding)

so that a centralised critic can put a world's rows back together into one graph, once per world
(:func:`gbsrl_sb3.nn.extractors.nearest_rows_per_world`). Full rows have no such block.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

STATE_DIM = 5
"""Own state (x, y, theta, v, w)."""
GOAL_DIM = 3
"""Relative goal (dx_g, dy_g, dtheta_g) in the robot's frame."""
POSE_DIM = 3
"""Relative pose E_ij = (dx_ij, dy_ij, dtheta_ij)."""


class ObsParts(NamedTuple):
    """The blocks of a batch of observation rows (views, not copies)."""

    nodes: Any
    """``[B, n_max, node_dim]`` node features h_j of every slot."""
    poses: Any
    """``[B, n_max, 3]`` relative poses E_ij of every slot in the ego's frame."""
    comm: Any
    """``[B, n_max]`` 1 where slot j is within R_c of the ego (eq. 9), ego included."""
    present: Any
    """``[B, n_max]`` 1 for real agents, 0 for padding."""
    adjacency: Any
    """``[B, n_max, n_max]`` R_c topology among present slots with self-loops."""
    robots: Any = None
    """``[B, n_max]`` nearest rows only: the robot in each slot, its index in the world + 1 (0: padding)."""


@dataclass(frozen=True)
class ObsLayout:
    """Slices of one flat observation row.

    :param n_max: number of agent slots (N_max >= N; with ``nearest``, the ego and its neighbours)
    :param n_beams: LiDAR beams per robot (36 in the paper)
    :param nearest: the slots hold the ego and its nearest robots within R_c, not every robot of
        the world in robot order (the same blocks and a sixth, ``robots``, see the module docstring)
    """

    n_max: int = 8
    n_beams: int = 36
    nearest: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.n_max, (int, np.integer)) or self.n_max < 1:
            raise ValueError(f"ObsLayout: n_max must be an integer >= 1, got {self.n_max!r}")
        if not isinstance(self.n_beams, (int, np.integer)) or self.n_beams < 1:
            raise ValueError(f"ObsLayout: n_beams must be an integer >= 1, got {self.n_beams!r}")

    # --- sizes -------------------------------------------------------------------------
    @property
    def node_dim(self) -> int:
        """Size of one node h_j: LiDAR + own state + relative goal (44 for 36 beams)."""
        return self.n_beams + STATE_DIM + GOAL_DIM

    @property
    def lidar_slice(self) -> slice:
        """LiDAR ranges / R_max inside a node."""
        return slice(0, self.n_beams)

    @property
    def state_slice(self) -> slice:
        """Own state (x, y, theta, v, w) inside a node."""
        return slice(self.n_beams, self.n_beams + STATE_DIM)

    @property
    def goal_slice(self) -> slice:
        """Relative goal (dx_g, dy_g, dtheta_g) inside a node."""
        return slice(self.n_beams + STATE_DIM, self.node_dim)

    @property
    def _sizes(self) -> tuple[int, ...]:
        n = self.n_max
        return (n * self.node_dim, n * POSE_DIM, n, n, n * n, *((n,) if self.nearest else ()))

    @functools.cached_property
    def _cuts(self) -> tuple[int, ...]:
        return tuple(int(c) for c in np.cumsum((0, *self._sizes)))

    @property
    def size(self) -> int:
        """Length of one flat observation row."""
        return sum(self._sizes)

    @classmethod
    def from_size(cls, size: int, n_beams: int = 36) -> ObsLayout:
        """Recover the layout from a row length, given the beam count.

        :param size: length of a flat observation row
        :param n_beams: LiDAR beams per robot
        :return: the unique full-row layout of that size (nearest rows: pass their layout)
        """
        # size = n^2 + n * (node_dim + POSE_DIM + 2), solve the quadratic for n
        b = n_beams + STATE_DIM + GOAL_DIM + POSE_DIM + 2
        n = round((-b + np.sqrt(b * b + 4 * size)) / 2)
        if n < 1 or cls(n, n_beams).size != size:
            raise ValueError(
                f"an observation of size {size} matches no ObsLayout with n_beams={n_beams}; "
                "pass layout=ObsLayout(n_max=..., n_beams=...) in policy_kwargs"
            )
        return cls(n, n_beams)

    # --- slicing and building ----------------------------------------------------------
    def split(self, obs: Any) -> ObsParts:
        """Slice a batch of rows into its blocks.

        :param obs: ``[B, size]`` numpy array or torch tensor
        :return: views of the blocks (five, six for nearest rows), shapes in :class:`ObsParts`
        """
        if obs.shape[-1] != self.size:
            raise ValueError(f"observation rows have length {obs.shape[-1]}, {self} expects {self.size}")
        n, batch = self.n_max, obs.shape[:-1]
        c = self._cuts
        blocks = [obs[..., c[k] : c[k + 1]] for k in range(len(c) - 1)]
        return ObsParts(
            nodes=blocks[0].reshape(*batch, n, self.node_dim),
            poses=blocks[1].reshape(*batch, n, POSE_DIM),
            comm=blocks[2],
            present=blocks[3],
            adjacency=blocks[4].reshape(*batch, n, n),
            robots=blocks[5] if self.nearest else None,
        )

    def build(
        self,
        nodes: np.ndarray,
        poses: np.ndarray,
        comm: np.ndarray,
        present: np.ndarray,
        adjacency: np.ndarray,
        robots: np.ndarray | None = None,
    ) -> np.ndarray:
        """Concatenate the blocks into flat rows (inverse of :meth:`split`).

        :param nodes: ``[B, n_max, node_dim]``
        :param poses: ``[B, n_max, 3]``
        :param comm: ``[B, n_max]`` boolean or 0/1
        :param present: ``[B, n_max]`` boolean or 0/1
        :param adjacency: ``[B, n_max, n_max]`` boolean or 0/1
        :param robots: ``[B, n_max]`` nearest rows only (and required there): each slot's robot index + 1, 0 for padding
        :return: ``[B, size]`` float32 rows
        """
        if (robots is not None) != self.nearest:
            raise ValueError(f"ObsLayout.build: robots= is {'required' if self.nearest else 'only'} for nearest rows ({self})")
        b = nodes.shape[0]
        parts = (nodes, poses, comm, present, adjacency, *(() if robots is None else (robots,)))
        return np.concatenate([np.asarray(p, dtype=np.float32).reshape(b, -1) for p in parts], axis=1)
