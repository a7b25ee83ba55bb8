"""Seeing an episode: a recorded trajectory, rendered with matplotlib.

`record(...)` replays one episode exactly as the simulator runs it (same
reset and step, a lax.scan over t_max steps; after the end the state is
frozen) and returns NumPy arrays. The drawing functions only read those arrays:
the launch phase with the attackers' paths (the paper's Figure 1a), a later
moment with destroyed drones muted (Figure 1b), and an animated GIF.
"""

from __future__ import annotations

import io
import tempfile
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from hdsl.runtime.sim import Cause
from hdsl.runtime.storage import _write_bytes

BLUE, RED, MUTED, TARGET = "#1f5fbf", "#c8282d", "#b8b8b8", "#2b2b2b"


@dataclass(repr=False)
class Trace:
    """One recorded episode: every agent's position and life at every step, and how it ended."""

    blue_pos: np.ndarray  # (T+1, N, 2)
    blue_alive: np.ndarray  # (T+1, N)
    red_pos: np.ndarray  # (T+1, R, 2)
    red_alive: np.ndarray  # (T+1, R)
    target_alive: np.ndarray  # (T+1,)
    end_step: int
    cause: Cause  # an IntEnum (compares equal to its int): REDS_DESTROYED, TARGET_HIT, BLUES_DESTROYED, TIMEOUT
    reds_destroyed: int
    blues_lost: int
    win: bool
    dt: float
    blue_squad: np.ndarray  # (N,)
    red_group: np.ndarray  # (R,)
    target: tuple[float, float]
    target_radius: float
    warehouses: np.ndarray

    def __repr__(self) -> str:
        return (f"Trace({self.blue_pos.shape[1]} blues vs {self.red_pos.shape[1]} reds, {'win' if self.win else 'loss'}: "
                f"{self.cause.name} at step {self.end_step} ({self.end_step * self.dt:.1f} s), "
                f"{self.reds_destroyed} reds destroyed, {self.blues_lost} blues lost)")


def record(key, chromosome, tables, config) -> Trace:
    from hdsl.runtime.sim import outcome, reset, step

    @jax.jit
    def run(key, chromosome):
        s0 = reset(key, chromosome, tables, config)

        def body(s, _):
            s2 = step(key, s, chromosome, tables, config)
            return s2, (s2.blue.pos, s2.blue.alive, s2.red.pos, s2.red.alive, s2.target_alive)

        final, hist = jax.lax.scan(body, s0, None, length=config.t_max)
        first = (s0.blue.pos, s0.blue.alive, s0.red.pos, s0.red.alive, s0.target_alive)
        hist = tuple(jax.numpy.concatenate([a[None], b]) for a, b in zip(first, hist))
        return hist, outcome(final), s0.blue.squad, s0.red.squad

    hist, out, squad, group = run(key, chromosome)
    hist = [np.asarray(h) for h in hist]
    end = int(out.steps)
    return Trace(hist[0], hist[1], hist[2], hist[3], hist[4], end, Cause(int(out.cause)), int(out.reds_destroyed), int(out.blues_lost),
                 bool(out.win), float(config.dt),
                 np.asarray(squad), np.asarray(group), tuple(config.target), float(config.target_radius),
                 np.asarray(config.warehouses))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _frame(ax, tr: Trace, t: int, paths: bool, title: str) -> None:
    ax.clear()
    # the paper's ring fits in 1.05; a widened ring (SimConfig.red_ring_reds) needs its launch radius
    launch = np.hypot(tr.red_pos[0, :, 0] - tr.target[0], tr.red_pos[0, :, 1] - tr.target[1]) if tr.red_pos.shape[1] else np.zeros(1)
    lim = max(1.05, 1.05 * float(launch.max()))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.add_patch(_plt().Circle(tr.target, max(tr.target_radius, 0.02), color=TARGET if tr.target_alive[t] else MUTED, zorder=3))
    ax.scatter(tr.warehouses[:, 0], tr.warehouses[:, 1], marker="s", s=30, facecolors="none", edgecolors="#666", zorder=2, label="warehouse")
    end = tr.end_step
    if paths:  # the attackers' whole paths (Figure 1a)
        for j in range(tr.red_pos.shape[1]):
            alive_until = int(np.argmin(tr.red_alive[: end + 1, j])) if not tr.red_alive[end, j] else end
            ax.plot(tr.red_pos[: alive_until + 1, j, 0], tr.red_pos[: alive_until + 1, j, 1], "--", color=RED, lw=0.8, alpha=0.6)
    else:  # recent trails
        lo = max(0, t - 25)
        for j in range(tr.red_pos.shape[1]):
            ax.plot(tr.red_pos[lo : t + 1, j, 0], tr.red_pos[lo : t + 1, j, 1], color=RED if tr.red_alive[t, j] else MUTED, lw=0.7, alpha=0.7)
        for i in range(tr.blue_pos.shape[1]):
            ax.plot(tr.blue_pos[lo : t + 1, i, 0], tr.blue_pos[lo : t + 1, i, 1], color=BLUE if tr.blue_alive[t, i] else MUTED, lw=0.7, alpha=0.7)
    for _side, pos, alive, colour, marker in (("red", tr.red_pos, tr.red_alive, RED, "v"), ("blue", tr.blue_pos, tr.blue_alive, BLUE, "^")):
        a = alive[t]
        ax.scatter(pos[t, a, 0], pos[t, a, 1], c=colour, marker=marker, s=28, zorder=4)
        ax.scatter(pos[t, ~a, 0], pos[t, ~a, 1], c=MUTED, marker="x", s=22, zorder=3)
    ax.set_title(title, fontsize=9)


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    _write_bytes(Path(path), buf.getvalue())
    return Path(path)


def launch_png(tr: Trace, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    _frame(ax, tr, 0, True, f"launch: {tr.red_pos.shape[1]} attackers, {tr.blue_pos.shape[1]} defenders (attacker paths dashed)")
    return _save(fig, path)


def later_step(tr: Trace) -> int:
    """The step moment_png draws by default: 60% of the way to the episode's end."""
    return max(0, min(int(tr.end_step * 0.6), tr.red_pos.shape[0] - 1))


def end_step(tr: Trace) -> int:
    """The animation's last frame: the step the episode ended at."""
    return min(tr.end_step, tr.red_pos.shape[0] - 1)


def moment_png(tr: Trace, path: Path, t: int | None = None) -> Path:
    plt = _plt()
    t = later_step(tr) if t is None else max(0, min(int(t), tr.red_pos.shape[0] - 1))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    _frame(ax, tr, t, False, f"t = {t * tr.dt:.1f} s (step {t}); destroyed drones muted")
    return _save(fig, path)


CAUSES = {1: "blue wins: every attacker destroyed", 2: "the target was hit", 3: "every defender destroyed", 4: "time limit"}


def animation_gif(tr: Trace, path: Path, fps: int = 15, max_frames: int = 120) -> Path:
    plt = _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    last = end_step(tr)
    frames = np.unique(np.linspace(0, last, num=min(max_frames, last + 1)).astype(int))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))

    def draw(t):
        label = CAUSES.get(tr.cause, "") if t == last else ""
        _frame(ax, tr, int(t), False, f"t = {t * tr.dt:.1f} s  {label}")

    anim = FuncAnimation(fig, draw, frames=frames)
    with tempfile.TemporaryDirectory() as scratch:  # private to this process (several may render the same run)
        tmp = Path(scratch) / "animation.gif"
        anim.save(str(tmp), writer=PillowWriter(fps=fps))
        plt.close(fig)
        data = tmp.read_bytes()
    _write_bytes(Path(path), data)
    return Path(path)


def render_all(tr: Trace, out_dir: Path, stem: str = "episode", gif: bool = True) -> list[Path]:
    out_dir = Path(out_dir)
    paths = [launch_png(tr, out_dir / f"{stem}_launch.png"), moment_png(tr, out_dir / f"{stem}_later.png")]
    if gif:
        paths.append(animation_gif(tr, out_dir / f"{stem}.gif"))
    return paths
