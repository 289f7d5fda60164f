"""Figures in the style of the paper's figures 4 and 5 (matplotlib, Agg backend).

Left: R and S, the intruder's path, the boats at four instants (a, b, c, d)
with arrows for their motion along S. Right: the arc-length coordinates of
the boats and of the intruder's projection over time.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_run", "instants", "boat_colours"]


def boat_colours(n: int) -> list:
    """n distinct boat colours, none of them the guarded line's red, the crossing's orange or the
    intercept green (tab10 without those three; tab20's pale halves beyond seven boats)."""
    import matplotlib

    tab10 = matplotlib.colormaps["tab10"].colors
    tab20 = matplotlib.colormaps["tab20"].colors
    order = (0, 4, 5, 9, 6, 8, 7)                   # blue purple brown cyan pink olive grey
    pool = [tab10[i] for i in order] + [tab20[2 * i + 1] for i in order]
    return [pool[i % len(pool)] for i in range(n)]


def instants(result, count: int = 4) -> np.ndarray:
    """Sample indices of the four instants drawn.

    For a waypoint intruder: when it is nearest each waypoint (the paper's a, b,
    c, d), the last one at the crossing; otherwise evenly spaced up to the end.
    """
    t = result.t_s
    last = t.size - 1
    pol = result.policies[0] if result.policies else None
    if pol is not None and getattr(pol, "name", "") == "waypoints":
        xy = result.intruders_xy_m[:, 0, :]
        idx = [int(np.argmin(np.hypot(*(xy - p).T))) for p in pol.path]
        idx = sorted(set(idx))
        if len(idx) > count:
            idx = idx[-count:]
        if idx[-1] != last:
            idx[-1] = last
        return np.asarray(idx)
    return np.unique(np.round(np.linspace(0, last, count + 1)[1:]).astype(int))


def plot_run(region, result, out_path, *, title: str = "") -> None:
    """Draw one simulated run (a ``guidance.sim.SimResult``) to ``out_path`` (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bd = region.boundary
    fig, (ax, ay) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1.15, 1]})
    ext = np.asarray(region.polygon.exterior.coords)
    ax.fill(ext[:, 0], ext[:, 1], color="#dcecf7", zorder=0, label="R (water)")
    for hole in region.polygon.interiors:
        h = np.asarray(hole.coords)
        ax.fill(h[:, 0], h[:, 1], color="white", zorder=1)
    ax.plot(bd.vertices[:, 0], bd.vertices[:, 1], color="#c0392b", lw=3, zorder=2, label="S (guarded)")
    ax.annotate("P1", bd.p1, textcoords="offset points", xytext=(-12, -12))
    ax.annotate("P2", bd.p2, textcoords="offset points", xytext=(4, -12))
    xy = result.intruders_xy_m
    m = xy.shape[1]
    for j in range(m):
        ax.plot(xy[:, j, 0], xy[:, j, 1], color="k", lw=1.2, zorder=3,
                label="intruder path" if j == 0 else None)
        ax.plot(*xy[0, j], marker="o", color="k", ms=5, zorder=4)
    idx = instants(result)
    colours = plt.cm.viridis(np.linspace(0.1, 0.9, idx.size))
    span = max(np.ptp(ext[:, 0]), np.ptp(ext[:, 1]))
    arrow = 0.06 * span
    for lab, i, col in zip("abcdefgh", idx, colours):
        c = result.boats_s_m[i]
        u = result.boats_u_m_s[i] if i < result.boats_u_m_s.shape[0] else np.zeros_like(c)
        if i == result.t_s.size - 1 and i > 0:
            u = result.boats_u_m_s[i - 1]
        p = bd.point_at(c)
        tan = bd.tangent_at(c)
        ax.scatter(p[:, 0], p[:, 1], s=40, color=col, edgecolor="k", zorder=5)
        vr = max(np.max(np.abs(result.boats_u_m_s)), 1e-9)
        for pk, tk, uk in zip(p, tan, u):
            if abs(uk) > 1e-9:
                d = tk * arrow * uk / vr
                ax.annotate("", xy=pk + d, xytext=pk,
                            arrowprops=dict(arrowstyle="->", color=col, lw=1.5), zorder=6)
        for j in range(m):
            ax.plot(*xy[i, j], marker="s", color=col, ms=6, zorder=6)
            ax.annotate(lab, xy[i, j], textcoords="offset points", xytext=(5, 5), fontsize=11, weight="bold")
    for o in result.outcomes:
        if o.x_cross_m is not None:
            ax.plot(*o.x_cross_m, marker="x", color="#c0392b", ms=10, mew=2, zorder=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("boats at instants a-d (arrows: motion along S)", fontsize=10)

    t = result.t_s
    for i, col in enumerate(boat_colours(result.boats_s_m.shape[1])):
        ay.plot(t, result.boats_s_m[:, i], lw=1.3, color=col, label=f"boat {i + 1}")
    for j in range(m):
        s_int = bd.arclength_of(xy[:, j, :])
        ay.plot(t, s_int, "k--", lw=1.5, label="intruder c(x)" if j == 0 else None)
    for lab, i in zip("abcdefgh", idx):
        ay.axvline(t[i], color="0.7", lw=0.8)
        ay.annotate(lab, (t[i], bd.length_m), textcoords="offset points", xytext=(2, -12))
    ay.set_xlabel("t (s)")
    ay.set_ylabel("arc length on S (m)")
    ay.set_ylim(-0.02 * bd.length_m, 1.05 * bd.length_m)
    ay.legend(loc="best", fontsize=8)
    o = result.outcomes[0]
    miss = "-" if o.miss_m is None else f"{o.miss_m:.2f} m"
    ay.set_title(f"{o.outcome}, miss {miss}, eps = {result.eps_m:g} m", fontsize=10)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
