"""Figures: the paper's Fig. 7 (3-D path with transition) and Figs. 8/9 (tensions over time)."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.core.trajectories import TransitionFromRest


def save_figure(fig, path: str) -> None:
    """A matplotlib Figure (no pyplot, no backend switch) written atomically; the format from path."""
    buf = io.BytesIO()
    fig.savefig(buf, format=path.rsplit(".", 1)[-1] if "." in path else "png", dpi=120)
    atomic_write(path, lambda f: f.write(buf.getvalue()), binary=True)


def plot_trajectory(reference: TransitionFromRest, path: str, periods: int = 1) -> None:
    """Plot a trajectory's position, orientation and tensions against time to a PNG."""
    traj = reference.trajectory
    T = reference.episode_duration(periods)
    t = np.linspace(0, T, int(T * 400) + 1)
    s = reference.sample(t)
    ff = inverse_dynamics(traj.robot, s)
    tr = t < reference.duration
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-d projection)

    fig = Figure(figsize=(13, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    b = traj.robot.b
    ring = np.vstack([b, b[:1]])
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], "k-", lw=1, label="cable exits $B_j$")
    ax.scatter(b[:, 0], b[:, 1], b[:, 2], c="k", s=15)
    ax.plot(*s.p[tr].T, color="tab:orange", lw=1.2, label="transition from rest")
    ax.plot(*s.p[~tr].T, color="tab:blue", lw=1.6, label="periodic trajectory")
    for i in np.linspace(0, len(t) - 1, 12).astype(int)[1:]:
        A = s.p[i] + traj.robot.a[:3] @ s.Q[i].T  # the three attachment points
        ax.plot(*np.vstack([A, A[:1]]).T, color="0.4", lw=0.8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{traj.name}: path (cf. paper Fig. 7)")
    ax.legend(loc="upper left", fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    for j in range(6):
        ax2.plot(t, ff.tension[:, j], lw=1.1, label=f"cable {j + 1}")
    ax2.axvline(reference.duration, color="0.5", ls="--", lw=1)
    ax2.text(reference.duration, ax2.get_ylim()[1] * 0.97, " periodic", va="top", fontsize=8)
    ax2.axhline(0, color="k", lw=0.8)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("tension [N]")
    ax2.set_title("exact feedforward tensions (cf. paper Figs. 8-9)")
    ax2.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def plot_learning_curve(csv_path: str, path: str, title: str = "") -> None:
    """Validation reward and RMS ratio to the feedforward baseline against env steps and active
    wall time, from an agent's learning_curve.csv (older agents: reward against steps only)."""
    from matplotlib.figure import Figure

    rows = np.genfromtxt(csv_path, delimiter=",", names=True)
    rows = np.atleast_1d(rows)
    cols = rows.dtype.names
    has_ratio = "validation_ratio_rms_position" in cols
    has_wall = "wall_time_s" in cols
    fig = Figure(figsize=(11, 4.2 * (2 if has_ratio else 1)))
    axes = np.atleast_2d(fig.subplots(2 if has_ratio else 1, 2 if has_wall else 1, squeeze=False))
    xs = [("timesteps", "env steps")] + ([("wall_time_s", "active wall time [s]")] if has_wall else [])
    ys = [("validation_mean_reward", "validation reward")] + (
        [("validation_ratio_rms_position", "validation RMS position / feedforward baseline's")] if has_ratio else [])
    for i, (ycol, ylabel) in enumerate(ys):
        for j, (xcol, xlabel) in enumerate(xs):
            ax = axes[i, j]
            ax.plot(rows[xcol], rows[ycol], "o-", ms=3, lw=1)
            if ycol == "validation_ratio_rms_position":
                ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
    if not has_ratio:
        axes[0, 0].set_title("(this agent's record has no validation RMS ratio or wall time)", fontsize=9)
    fig.suptitle(title or "learning curve")
    fig.tight_layout()
    save_figure(fig, path)
