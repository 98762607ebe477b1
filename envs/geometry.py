"""Pure, batch-first numpy geometry for the navigation env: kinematics, ray casting, distances.

Shapes use R robots, B beams, S segments and C circles; ``...`` are optional leading
dimensions (a batch of worlds, see :mod:`envs.engine`). Obstacles are reduced to two
primitives: line segments (walls, polygon and rectangle edges, linestrings) and circles
(round obstacles and the robots themselves).
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi).

    :param a: angles in radians, any shape
    :return: wrapped angles, same shape
    """
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def integrate_unicycle(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of eq. (1) for constant (v, w) over dt.

    The robot moves along a circular arc; its chord has length ``v dt sinc(w dt / 2)`` and points
    along ``theta + w dt / 2``. This form is exact for every w, including w = 0, with no
    branch and no division by a small w.

    :param pose: ``[..., R, 3]`` poses (x, y, theta)
    :param v: ``[..., R]`` linear velocities
    :param w: ``[..., R]`` angular velocities
    :param dt: time step in seconds
    :return: ``[..., R, 3]`` poses after dt, theta wrapped to [-pi, pi)
    """
    half = 0.5 * w * dt  # [..., R]
    sinc = np.divide(np.sin(half), half, out=np.ones_like(half), where=half != 0)  # [..., R] sin(x) / x
    chord = v * dt * sinc  # [..., R]
    heading = pose[..., 2] + half  # [..., R]
    out = np.empty_like(pose)
    out[..., 0] = pose[..., 0] + chord * np.cos(heading)
    out[..., 1] = pose[..., 1] + chord * np.sin(heading)
    out[..., 2] = wrap_angle(pose[..., 2] + w * dt)
    return out


def cast_rays(
    origins: np.ndarray,
    angles: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    r_max: float,
    circle_mask: np.ndarray | None = None,
) -> np.ndarray:
    """Range of the first hit of every ray, vectorised over worlds x robots x beams x shapes.

    A ray p + t d meets the segment a + s e where ``t = (w x e) / (d x e)`` and
    ``s = (w x d) / (d x e)`` with w = a - p, 0 <= s <= 1; it meets a circle (c, r) at
    ``t = d.(c - p) - sqrt(r^2 - |c - p|^2 + (d.(c - p))^2)``. The cost is a fixed number of
    numpy calls whatever the number of shapes and worlds. The reference that the engine's
    compiled cast (:func:`envs.lidar_jit.cast_rays_jit`) is tested against, bit for bit, and
    what the engine casts with where numba does not import. Leading dimensions ``...`` (worlds)
    are shared by every argument; each world's rays see only that world's shapes. A degenerate
    segment (a == b) and a circle of radius 0 beyond r_max are never hit: they pad worlds with
    fewer shapes.

    :param origins: ``[..., R, 2]`` ray origins (the robots' centres)
    :param angles: ``[..., R, B]`` absolute beam directions in radians
    :param segments: ``[..., S, 2, 2]`` segments (endpoints a, b)
    :param circles: ``[..., C, 3]`` circles (x, y, radius)
    :param r_max: maximum range; a ray that hits nothing within it reads r_max
    :param circle_mask: optional ``[..., R, C]`` boolean (broadcast), False for circles a ray
        must ignore (a robot's own footprint)
    :return: ``[..., R, B]`` ranges in [0, r_max]
    """
    # shapes on the leading axis: the final min is then an elementwise reduction
    dx, dy = np.cos(angles), np.sin(angles)  # [..., R, B]
    ox, oy = origins[..., 0, None], origins[..., 1, None]  # [..., R, 1]
    hits = []
    if segments.shape[-3]:
        seg = np.moveaxis(segments, -3, 0)  # [S, ..., 2, 2]
        ax, ay = seg[..., 0, 0, None, None], seg[..., 0, 1, None, None]  # [S, ..., 1, 1]
        ex, ey = seg[..., 1, 0, None, None] - ax, seg[..., 1, 1, None, None] - ay  # [S, ..., 1, 1]
        wx, wy = ax - ox, ay - oy  # [S, ..., R, 1]
        denom = dx * ey - dy * ex  # [S, ..., R, B]   d x e
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / denom  # [S, ..., R, B]
            t = (wx * ey - wy * ex) * inv  # [S, ..., R, B]   (w x e) / (d x e)
            s = (wx * dy - wy * dx) * inv  # [S, ..., R, B]   (w x d) / (d x e)
        t[~((t >= 0) & (np.abs(s - 0.5) <= 0.5))] = np.inf  # NaN / inf compare False: parallel rays miss
        hits.append(t)
    if circles.shape[-2]:
        circ = np.moveaxis(circles, -2, 0)  # [C, ..., 3]
        rx, ry = circ[..., 0, None] - origins[..., 0], circ[..., 1, None] - origins[..., 1]  # [C, ..., R]
        r2 = circ[..., 2, None] ** 2  # [C, ..., 1]
        if circle_mask is not None:
            mask = np.broadcast_to(circle_mask, (*origins.shape[:-1], circles.shape[-2]))  # [..., R, C]
            r2 = np.where(np.moveaxis(mask, -1, 0), r2, -1.0)  # [C, ..., R] ignored circles never intersect
        rx, ry = rx[..., None], ry[..., None]  # [C, ..., R, 1]
        proj = dx * rx + dy * ry  # [C, ..., R, B]
        disc = (r2[..., None] - rx * rx - ry * ry) + proj * proj  # [C, ..., R, B]
        root = np.sqrt(np.maximum(disc, 0.0))  # [C, ..., R, B]
        t = np.maximum(proj - root, 0.0)  # [C, ..., R, B] an origin inside a circle reads 0
        t[(disc < 0) | (proj + root < 0)] = np.inf
        hits.append(t)
    best = np.full(angles.shape, r_max, dtype=angles.dtype)  # [..., R, B]
    for t in hits:
        np.minimum(best, t.min(axis=0), out=best)
    best += 0.0  # -0.0 (a ray from a segment's end) reads +0.0, whichever zero the minimum kept
    return best


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Euclidean distance of every point to every segment.

    :param points: ``[..., P, 2]``
    :param segments: ``[..., S, 2, 2]`` (leading dimensions shared with ``points``)
    :return: ``[..., P, S]`` distances
    """
    ax, ay = segments[..., None, :, 0, 0], segments[..., None, :, 0, 1]  # [..., 1, S]
    ex, ey = segments[..., None, :, 1, 0] - ax, segments[..., None, :, 1, 1] - ay  # [..., 1, S]
    rx, ry = points[..., 0, None] - ax, points[..., 1, None] - ay  # [..., P, S]
    s = np.minimum(np.maximum((rx * ex + ry * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0.0), 1.0)  # [..., P, S]
    dx, dy = rx - s * ex, ry - s * ey  # [..., P, S]
    return np.sqrt(dx * dx + dy * dy)


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule point-in-polygon test.

    :param points: ``[P, 2]``
    :param polygon: ``[K, 2]`` vertices of a simple closed polygon (not repeated at the end)
    :return: ``[P]`` boolean, True inside
    """
    x, y = points[:, 0:1], points[:, 1:2]  # [P, 1]
    x0, y0 = polygon[:, 0], polygon[:, 1]  # [K]
    nxt = np.concatenate([polygon[1:], polygon[:1]])  # [K, 2] the next vertex of each
    x1, y1 = nxt[:, 0], nxt[:, 1]  # [K]
    crosses = (y0 > y) != (y1 > y)  # [P, K]
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)  # [P, K]
    return ((crosses & (x < x_at)).sum(axis=1) % 2) == 1


def polygon_segments(vertices: np.ndarray, closed: bool = True) -> np.ndarray:
    """Edges of a polygon (closed) or a linestring (open).

    :param vertices: ``[K, 2]``
    :param closed: join the last vertex to the first
    :return: ``[K, 2, 2]`` if closed else ``[K - 1, 2, 2]``
    """
    v = np.asarray(vertices, dtype=np.float64)
    if closed:
        return np.stack([v, np.concatenate([v[1:], v[:1]])], axis=1)
    return np.stack([v[:-1], v[1:]], axis=1)


def rectangle_vertices(x: float, y: float, theta: float, length: float, width: float) -> np.ndarray:
    """Corners of a rectangle with ``length`` along its body x axis and ``width`` along y.

    :return: ``[4, 2]`` vertices, counter-clockwise
    """
    hx, hy = 0.5 * length, 0.5 * width
    body = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return transform_points(body, x, y, theta)


def transform_points(points: np.ndarray, x: float, y: float, theta: float) -> np.ndarray:
    """Body-frame points to the world frame for a body at pose (x, y, theta).

    :param points: ``[K, 2]``
    :return: ``[K, 2]``
    """
    c, s = np.cos(theta), np.sin(theta)
    p = np.asarray(points, dtype=np.float64)
    return np.stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]], axis=1)


def relative_pose_components(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """E_ij: the pose of j in the frame of i (sec. IV-C), as three ``[..., R, R]`` arrays.

    :param pose: ``[..., R, 3]`` world poses
    :return: ``(dx_ij, dy_ij, dtheta_ij)``, each ``[..., R, R]``, zero on the diagonal
    """
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    dx, dy = x[..., None, :] - x[..., :, None], y[..., None, :] - y[..., :, None]  # [..., R, R] world frame
    c, s = np.cos(th)[..., :, None], np.sin(th)[..., :, None]  # [..., R, 1]
    return c * dx + s * dy, c * dy - s * dx, wrap_angle(th[..., None, :] - th[..., :, None])


def relative_pose_pairs(pose_i: np.ndarray, pose_j: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """E_ij of given pairs: the pose of j in the frame of i (sec. IV-C), the arithmetic of
    :func:`relative_pose_components` on ``[..., 3]`` poses paired elementwise.

    :param pose_i: ``[..., 3]`` the egos' world poses
    :param pose_j: ``[..., 3]`` the others' world poses
    :return: ``(dx_ij, dy_ij, dtheta_ij)``, each ``[...]``
    """
    dx, dy = pose_j[..., 0] - pose_i[..., 0], pose_j[..., 1] - pose_i[..., 1]  # world frame
    c, s = np.cos(pose_i[..., 2]), np.sin(pose_i[..., 2])
    return c * dx + s * dy, c * dy - s * dx, wrap_angle(pose_j[..., 2] - pose_i[..., 2])


def relative_poses(pose: np.ndarray) -> np.ndarray:
    """E_ij: the pose of j in the frame of i (sec. IV-C).

    :param pose: ``[..., R, 3]`` world poses
    :return: ``[..., R, R, 3]`` (dx_ij, dy_ij, dtheta_ij) with E_ii = 0
    """
    return np.stack(relative_pose_components(pose), axis=-1)
