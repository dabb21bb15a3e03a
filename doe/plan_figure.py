"""A plan drawn as the robot in 3-D at each of its poses (figure of the HTML reports).

The stick figure of a pose joins the base origin, the joint origins and the
flange origin (:meth:`model.robot.Robot.skeleton`) and the TCP, all
from the robot's own kinematics (nominal geometry), in the robot base frame
[mm]. The reference points are dots; the work-cell box is a wire frame; keep-out
boxes are red translucent boxes; tracker placements are black triangles; test
poses are drawn dashed in red.
"""

import numpy as np

__all__ = ["plan_figure", "box_edges"]


def box_edges(lo, hi):
    """The 12 edges of the axis-aligned box [lo, hi] [mm]: array, shape (12, 2, 3)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)])
    return np.array([(corners[i], corners[j]) for i in range(8) for j in range(i + 1, 8)
                     if bin(i ^ j).count("1") == 1])


def _box_faces(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    faces = []
    for a in range(3):
        b, c = [k for k in range(3) if k != a]
        for side in (lo[a], hi[a]):
            quad = []
            for u, v in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.empty(3)
                p[a] = side
                p[b] = (lo[b], hi[b])[u]
                p[c] = (lo[c], hi[c])[v]
                quad.append(p)
            faces.append(quad)
    return faces


def _skeleton(robot, q):
    """Stick figure and reference points of each pose, from one chain evaluation (nominal geometry).

    Returns the polyline base origin, joint origins, flange origin, TCP: (K, n_joints + 3, 3) [mm],
    and the reference points: (K, n_points, 3) [mm].
    """
    q = np.atleast_2d(q)
    points = np.vstack([robot.tool_points, np.asarray(robot.tcp, float)[None, :]])
    _, origins, positions = robot.skeleton(q, points=points)
    base = np.zeros((q.shape[0], 1, 3))
    return np.concatenate([base, origins, positions[:, -1:]], axis=1), positions[:, :-1]


def plan_figure(robot, q, *, test_poses=None, trackers=None, stations=(), keep_out=None, title=None):
    """A matplotlib figure of the robot at every pose of ``q``.

    Parameters
    ----------
    robot : Robot
    q : array, shape (m, n_joints), [deg or mm]
        The plan's distinct poses.
    test_poses : array, shape (n_test_poses, n_joints), [deg or mm], optional
    trackers : dict station id -> array (3,), [mm in the base frame], optional
        Tracker placements.
    stations : sequence of str, optional
        Station of each pose (a dotted line joins its reference points to its tracker).
    keep_out : sequence of (min (3,), max (3,)) [mm in the base frame], optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from model.html_report import pyplot

    plt = pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(8.5, 6.8))
    ax = fig.add_subplot(projection="3d")
    bones, points = _skeleton(robot, q)
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, max(len(bones), 1)))
    extent = [bones.reshape(-1, 3), points.reshape(-1, 3)]
    for k, (bone, colour) in enumerate(zip(bones, colours)):
        ax.plot(*bone.T, "-", color=colour, lw=1.4, alpha=0.85)
        ax.plot(*bone[1:-2].T, "o", color=colour, ms=2.5, alpha=0.85)
        ax.text(*bone[-1], f" {k + 1}", fontsize=7, color="0.15")
    ax.plot(*points.reshape(-1, 3).T, ".", color="0.35", ms=2.5, label="reference points")
    ax.plot([], [], "-", color=colours[0], label=f"plan poses (1-{len(bones)}, pose number at the TCP)")
    if test_poses is not None:
        tp, _ = _skeleton(robot, test_poses)
        extent.append(tp.reshape(-1, 3))
        for k, bone in enumerate(tp):
            ax.plot(*bone.T, "--", color="tab:red", lw=2.0, label="test pose" if k == 0 else None)
    if robot.workcell is not None:
        for a, b in box_edges(*robot.workcell):
            ax.plot(*np.array([a, b]).T, color="0.55", lw=0.8)
        ax.plot([], [], color="0.55", lw=0.8, label="work-cell box")
        extent.append(np.array(robot.workcell))
    for k, (lo, hi) in enumerate(keep_out or ()):
        ax.add_collection3d(Poly3DCollection(_box_faces(lo, hi), facecolor="tab:red", alpha=0.15,
                                             edgecolor="tab:red", linewidths=0.6))
        ax.plot([], [], "s", color="tab:red", alpha=0.4, label="keep-out box" if k == 0 else None)
        extent.append(np.array([lo, hi], float))
    if trackers:
        t = np.array([trackers[s] for s in trackers], dtype=float)
        ax.scatter(*t.T, marker="^", s=90, color="k", depthshade=False, label="tracker placement")
        for sid, p in trackers.items():
            ax.text(*p, f"  {sid}", fontsize=8)
        extent.append(t)
        for k, sid in enumerate(stations):
            if sid in trackers:
                seen = np.array([points[k].mean(axis=0), trackers[sid]])
                ax.plot(*seen.T, ":", color="0.3", lw=0.7, alpha=0.5)
    ax.scatter([0], [0], [0], marker="s", s=40, color="k", depthshade=False)
    everything = np.concatenate(extent)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    margin = 0.04 * float(np.max(hi - lo))
    lo, hi = lo - margin, hi + margin                        # the box's edges off the axes' edges
    span = hi - lo
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(np.maximum(span / span.max(), 0.2))
    for axis, s in zip((ax.xaxis, ax.yaxis, ax.zaxis), span):
        if s < 0.3 * span.max():
            axis.set_major_locator(plt.MaxNLocator(3))
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.view_init(elev=22, azim=-58)
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig
