"""Figures of recorded episodes: image trajectories, camera path, feature error, twist (PNG).

Per episode four PNGs in the output directory, named ``<bag>_ep<episode>_<figure>.png``:

- ``image``: each feature's trajectory in the image (image coordinates as recorded, v down), its
  start (circle) and the goal (cross);
- ``camera``: the camera centre's path in the goal frame [m], start and goal marked;
- ``error``: mean feature error [px] over iterations (measured, and true when recorded), log scale;
- ``twist``: the commanded linear [m/s] and angular [rad/s] velocity components over iterations.

Long episodes are decimated while they stream in (every other kept sample dropped when the buffer
fills), so memory stays bounded; start, goal and the last sample are always drawn.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vs_bag.read import Bag
from vs_bag.steps import EpisodeContext, EpisodeEnd, EpisodeStream, Steps

MAX_SAMPLES = 20000
"""Samples per episode kept for plotting."""
KEYS = ("iteration", "x", "y", "x_true", "y_true", "position", "twist")


class _Decimated:
    """The samples of one episode, at most MAX_SAMPLES, evenly thinned; the last one always kept."""

    def __init__(self):
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in KEYS}
        self.stride = 1
        self.count = 0  # samples seen
        self.kept = 0
        self.last: dict[str, np.ndarray] | None = None

    def add(self, c: dict[str, np.ndarray]) -> None:
        n = c["iteration"].size
        offset = (-self.count) % self.stride
        sel = np.arange(offset, n, self.stride)
        self.count += n
        self.last = {k: c[k][-1:] for k in KEYS}
        for k in KEYS:
            self.parts[k].append(c[k][sel])
        self.kept += sel.size
        while self.kept > MAX_SAMPLES:
            for k in KEYS:
                self.parts[k] = [np.concatenate(self.parts[k])[::2]]
            self.kept = self.parts["iteration"][0].size
            self.stride *= 2

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.parts.items()}
        if self.last is not None and (out["iteration"].size == 0 or out["iteration"][-1] != self.last["iteration"][0]):
            out = {k: np.concatenate([out[k], self.last[k]]) for k in KEYS}
        return out


def samples(stream: EpisodeStream, episode: int | None = None) -> Iterator[tuple[EpisodeContext, dict[str, np.ndarray]]]:
    """(context, decimated samples) of every episode of ``stream`` (or of ``episode`` only)."""
    kept: dict[int, _Decimated] = {}
    for event in stream:
        if isinstance(event, Steps):
            if episode is None or event.ctx.episode == episode:
                kept.setdefault(event.ctx.episode, _Decimated()).add(event.columns)
        elif isinstance(event, EpisodeEnd) and event.ctx.episode in kept:
            yield event.ctx, kept.pop(event.ctx.episode).arrays()


def plot_bag(bag: Bag, out_dir: Path, episode: int | None = None) -> tuple[list[Path], EpisodeStream]:
    """Write the figures of every episode of ``bag`` (or of ``episode`` only); their paths and the
    stream that read the bag."""
    from vs_bag.tools import require_messages

    stream = EpisodeStream(bag)
    written = []
    for ctx, arrays in samples(stream, episode):
        written.extend(plot_episode(ctx, arrays, out_dir))
    require_messages(stream)
    return written, stream


def _stem(ctx: EpisodeContext) -> str:
    name = ctx.bag.path.name
    if name.endswith(".mcap"):
        name = name[:-5]
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name) + f"_ep{ctx.episode}"


def plot_episode(ctx: EpisodeContext, a: dict[str, np.ndarray], out_dir: Path) -> list[Path]:
    """Save the four figures of one episode as PNGs in ``out_dir``; their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = _stem(ctx)
    return [_save(fig, out_dir / f"{stem}_{name}.png") for name, fig in figures(ctx, a).items()]


def figures(ctx: EpisodeContext, a: dict[str, np.ndarray]) -> dict:
    """The matplotlib figures (image, camera, error, twist) of one episode's samples ``a``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    title = f"{ctx.bag.path.name}: {ctx.label()}"
    if ctx.result:
        title += f"\nhalt {ctx.result['halt_reason']} after {ctx.result['iterations']} iterations"
    it = a["iteration"].astype(float)

    # image trajectories
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    x, y = a["x"], a["y"]
    n_points = x.shape[1] if x.ndim == 2 else 0
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(n_points):
        col = colors[i % len(colors)]
        ax.plot(x[:, i], y[:, i], "-", color=col, lw=1.0, label=f"point {i}")
        ax.plot(x[0, i], y[0, i], "o", color=col, ms=7, mfc="none")
    if ctx.goal_xy is not None:
        ax.plot(ctx.goal_xy[:, 0], ctx.goal_xy[:, 1], "kx", ms=9, mew=2, label="goal")
    ax.plot([], [], "ko", mfc="none", label="start")
    ax.set_xlabel("u (image x) [px]")
    ax.set_ylabel("v (image y) [px]")
    ax.invert_yaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    ax.set_title(title, fontsize="small")
    figs["image"] = fig

    # camera path
    p = a["position"]
    fig = plt.figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    if p.size and np.isfinite(p).any():
        ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", lw=1.2, label="camera centre")
        ax.scatter(*p[0], marker="o", s=40, label="start")
        ax.scatter(0.0, 0.0, 0.0, marker="x", s=60, color="k", label="goal")
        ax.legend(fontsize="small")
    else:
        ax.text2D(0.5, 0.5, "no camera_pose in this bag", transform=ax.transAxes, ha="center")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title + "\ncamera centre in the goal frame", fontsize="small")
    figs["camera"] = fig

    # feature error
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if ctx.goal_xy is not None and x.size and x.shape[1] == ctx.goal_xy.shape[0]:
        intr = ctx.intrinsics
        g = ctx.goal_xy
        if intr is not None:
            f, fs = intr.to_core(x, y), intr.to_core(g[:, 0], g[:, 1])
        else:
            f, fs = np.stack([x, y], -1), g
        err = np.mean(np.linalg.norm(f - fs, axis=-1), axis=-1)
        ax.semilogy(it, err, "-", label="measured")
        if np.isfinite(a["x_true"]).any():
            ft = intr.to_core(a["x_true"], a["y_true"]) if intr is not None else np.stack([a["x_true"], a["y_true"]], -1)
            ax.semilogy(it, np.mean(np.linalg.norm(ft - fs, axis=-1), axis=-1), "--", label="true")
        ax.legend(fontsize="small")
    ax.set_xlabel("iteration [-]")
    ax.set_ylabel("mean feature error [px]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title, fontsize="small")
    figs["error"] = fig

    # twist
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    tw = a["twist"]
    for i, name in enumerate(("v_x", "v_y", "v_z")):
        ax1.plot(it, tw[:, i], label=f"${name}$")
    for i, name in enumerate(("\\omega_x", "\\omega_y", "\\omega_z")):
        ax2.plot(it, tw[:, 3 + i], label=f"${name}$")
    ax1.set_ylabel("linear velocity [m/s]")
    ax2.set_ylabel("angular velocity [rad/s]")
    ax2.set_xlabel("iteration [-]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", ncol=3)
    ax1.set_title(title + "\ncommanded camera twist (camera frame)", fontsize="small")
    figs["twist"] = fig
    return figs


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
