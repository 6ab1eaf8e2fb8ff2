"""Host-side drawing of the striking env: table frames (PIL), the puck's predicted path, GIFs.

The drawing is host code (PIL). The trainer, `gdqn-jax play` and the Gymnasium face all draw
with `render_frame`, and the episodes drawn are the recorded rollouts of `env.rollout`, so a
frame of a rollout looks the same wherever it was played.

    frames = rollout_frames(env, params, (-5.0, 0.0), lambda s: teacher_action(s, params))
    write_gif(frames, "runs/demo/middle.gif", fps=20)
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
from PIL import Image, ImageDraw

from gdqn_jax.env import physics
from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.rollout import Episode, OnState, record_episode
from gdqn_jax.env.strike import EnvState, StrikeEnv
from gdqn_jax.files import atomic_write_bytes
from gdqn_jax.teachers.paper import teacher_action

DEFAULT_WIDTH = 480
_SUPERSAMPLE = 2  # draw at 2x and downsample: cheap anti-aliasing for the discs and lines
_MAX_BOUNCES = 64

# colours (RGB)
_BACKGROUND = (38, 42, 50)
_SURFACE = (232, 240, 248)
_RIM = (28, 56, 104)
_CENTRE = (200, 70, 70)
_SPAWN = (196, 206, 220)
_OWN_GOAL = (120, 120, 130)
_MOUTH = (40, 170, 80)
_TARGET = (240, 140, 20)
_TRAIL = (110, 150, 230)
_PATH = (235, 120, 20)
_MALLET = (36, 84, 196)
_MALLET_RIM = (14, 36, 100)
_PUCK = (30, 30, 34)
_TEXT = (230, 230, 235)

# Jitted single-table functions for the Gymnasium face's host-side stepping. One compile each
# per process, shared by every preset and instance: the params are arguments.
_ENV = StrikeEnv()
step_jit = jax.jit(lambda state, action, params: _ENV.step(None, state, action, params))
_DRAWING = StrikeEnv(draws=True)  # the task family's resets (a moving puck, a drawn world)
reset_jit = jax.jit(lambda key_seed, params, draws=False: (_DRAWING if draws else _ENV).reset(
    jax.random.key(key_seed), params), static_argnames="draws")
reset_at_jit = jax.jit(lambda params, puck_xy, puck_vel=None: _ENV.reset_at(params, puck_xy,
                                                                            puck_vel))
teacher_jit = jax.jit(teacher_action)
_fly_many = jax.jit(jax.vmap(physics.fly, in_axes=(None, None, 0, None)))
_crossing = jax.jit(physics.goal_crossing)


def _bounce_times(x, v, lo, hi, e, t_end):
    """Times in (0, t_end) at which a point bouncing between lo and hi (as in `fly_1d`) bounces."""
    e = min(max(float(e), 1e-6), 1.0)
    speed = abs(float(v))
    if speed <= 1e-12:
        return []
    far = hi if v > 0 else lo
    t = abs(far - x) / speed
    times = []
    while t < t_end and len(times) < _MAX_BOUNCES:
        times.append(t)
        speed *= e
        t += (hi - lo) / speed
    return times


def puck_path(params: EnvParams, pos, vel, horizon: float | None = None) -> np.ndarray:
    """The free puck's path from (pos, vel) as an [K, 2] polyline, wall bounces as vertices.

    A puck moving towards the opponent (v_x > 0) is followed to the goal line (the last point is
    the crossing of `physics.goal_crossing`); otherwise it is followed for `horizon` (default:
    the time to travel the table's length twice at its current speed, at most 200 steps). The
    points are `physics.fly` at the bounce times, so the path is the env's own flight exactly.
    """
    pos = np.asarray(pos, np.float64)
    vel = np.asarray(vel, np.float64)
    lo, hi = (np.asarray(b, np.float64) for b in params.puck_box)
    e = float(params.wall_restitution)
    cross = jax.device_get(_crossing(pos.astype(np.float32), vel.astype(np.float32), params))
    if bool(cross.crosses):
        t_end = float(cross.time)
    elif horizon is not None:
        t_end = float(horizon)
    else:
        speed = max(float(np.abs(vel).max()), 1e-12)
        t_end = min(2.0 * (hi[0] - lo[0]) / speed, 200.0 * float(params.dt))
    times = {0.0, t_end}
    for axis in (0, 1):
        times.update(_bounce_times(pos[axis], vel[axis], lo[axis], hi[axis], e, t_end))
    times = np.array(sorted(times), np.float32)
    points, _ = _fly_many(pos.astype(np.float32), vel.astype(np.float32), times, params)
    return np.asarray(points, np.float64)


@dataclass
class _Canvas:
    """World (table units) to pixel coordinates, y up."""

    scale: float
    x0: float
    y0: float
    width: int
    height: int

    def __call__(self, x, y):
        return (x - self.x0) * self.scale, (self.y0 - y) * self.scale

    def r(self, radius):
        return radius * self.scale


def frame_size(params: EnvParams, width: int = DEFAULT_WIDTH) -> tuple[int, int]:
    """(height, width) in pixels of `render_frame`'s frames for this table."""
    return _layout(params, width)[1:]


def _layout(params: EnvParams, width: int):
    x_min, x_max, y_max = float(params.x_min), float(params.x_max), float(params.y_max)
    margin = 0.06 * (x_max - x_min)
    scale = width / (x_max - x_min + 2 * margin)
    height = int(round((2 * y_max + 2 * margin) * scale))
    height += height % 2  # even sizes keep video encoders happy
    # y0 is the world y of the top pixel row: the table's centre sits in the frame's middle
    canvas = _Canvas(scale, x_min - margin, 0.5 * height / scale, width, height)
    return canvas, height, width


def render_frame(params: EnvParams, state: EnvState, trail=None, path=None,
                 size: int = DEFAULT_WIDTH, label: str | None = None) -> np.ndarray:
    """One frame of the table as an [H, W, 3] uint8 array (W = size, H from the table's aspect).

    Draws the rim, the centre line, the spawn box, both goals (the opponent's mouth in green),
    the target point x_g, the mallet's `trail` ([T, 2] positions), the puck's `path` ([K, 2], e.g.
    from `puck_path`) and the two discs to scale. `params` and `state` are for one table.
    """
    if int(size) < 16:
        raise ValueError(f"size = {size!r}: a frame must be at least 16 pixels wide")
    canvas, height, width = _layout(params, int(size))
    k = _SUPERSAMPLE
    big = _Canvas(canvas.scale * k, canvas.x0, canvas.y0, width * k, height * k)
    img = Image.new("RGB", (width * k, height * k), _BACKGROUND)
    draw = ImageDraw.Draw(img)
    p = jax.device_get(params)
    x_min, x_max, y_max = float(p.x_min), float(p.x_max), float(p.y_max)
    goal = float(p.goal_half_width)
    rim = max(1, round(0.004 * width * k))

    # goal pockets behind both goal lines, then the surface and the rim
    depth = 0.025 * (x_max - x_min)
    draw.rectangle([*big(x_min - depth, goal), *big(x_min, -goal)], fill=_OWN_GOAL)
    draw.rectangle([*big(x_max, goal), *big(x_max + depth, -goal)], fill=_MOUTH)
    draw.rectangle([*big(x_min, y_max), *big(x_max, -y_max)], fill=_SURFACE, outline=_RIM,
                   width=rim)
    draw.line([big(x_min, goal), big(x_min, -goal)], fill=_OWN_GOAL, width=rim * 2)
    draw.line([big(x_max, goal), big(x_max, -goal)], fill=_MOUTH, width=rim * 2)
    # centre line and the spawn box (where a random layout puts the puck)
    draw.line([big(0.0, y_max), big(0.0, -y_max)], fill=_CENTRE, width=max(1, rim // 2))
    draw.rectangle([*big(float(p.spawn_x_lo), float(p.spawn_y_hi)),
                    *big(float(p.spawn_x_hi), float(p.spawn_y_lo))], outline=_SPAWN,
                   width=max(1, rim // 2))
    # the target point x_g on the goal line
    tx, ty = big(x_max, float(p.target_y))
    tr = big.r(0.35 * float(p.puck_radius)) + 2 * k
    draw.ellipse([tx - tr, ty - tr, tx + tr, ty + tr], fill=_TARGET)

    if trail is not None and len(trail) > 1:
        pts = [big(float(x), float(y)) for x, y in np.asarray(trail, np.float64)]
        draw.line(pts, fill=_TRAIL, width=max(1, rim), joint="curve")
    if path is not None and len(path) > 1:
        pts = [big(float(x), float(y)) for x, y in np.asarray(path, np.float64)]
        draw.line(pts, fill=_PATH, width=max(1, rim), joint="curve")
        for x, y in pts[1:-1]:  # the bounces
            draw.ellipse([x - 2 * k, y - 2 * k, x + 2 * k, y + 2 * k], fill=_PATH)
        ex, ey = pts[-1]
        draw.line([(ex - 3 * k, ey - 3 * k), (ex + 3 * k, ey + 3 * k)], fill=_PATH, width=k)
        draw.line([(ex - 3 * k, ey + 3 * k), (ex + 3 * k, ey - 3 * k)], fill=_PATH, width=k)

    s = jax.device_get(state)
    mx, my = big(*map(float, np.asarray(s.mallet_pos)))
    mr = big.r(float(p.mallet_radius))
    draw.ellipse([mx - mr, my - mr, mx + mr, my + mr], fill=_MALLET, outline=_MALLET_RIM,
                 width=max(1, rim))
    hr = 0.35 * mr  # the mallet's handle
    draw.ellipse([mx - hr, my - hr, mx + hr, my + hr], fill=_MALLET_RIM)
    px, py = big(*map(float, np.asarray(s.puck_pos)))
    pr = big.r(float(p.puck_radius))
    draw.ellipse([px - pr, py - pr, px + pr, py + pr], fill=_PUCK)

    img = img.resize((width, height), Image.Resampling.BOX)
    if label is None:
        label = f"step {int(np.asarray(s.time))}"
    if label:
        ImageDraw.Draw(img).text((4, 2), label, fill=_TEXT)
    return np.asarray(img, dtype=np.uint8)


def write_gif(frames: Sequence[np.ndarray], path, fps: float = 20, hold_last: float = 1.0) -> Path:
    """Write [H, W, 3] uint8 frames as a looping GIF, atomically (temp file, then os.replace).

    The last frame is held for `hold_last` seconds so the end of an episode can be seen.
    """
    if len(frames) == 0:
        raise ValueError("write_gif: no frames")
    if not fps > 0:
        raise ValueError(f"write_gif: fps = {fps!r} must be positive")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
    ms = max(10, int(round(1000.0 / fps)))  # GIF delays are in hundredths of a second
    durations = [ms] * (len(images) - 1) + [max(ms, int(round(1000.0 * hold_last)))]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=durations, loop=0, disposal=1)
    atomic_write_bytes(path, buf.getvalue())
    return path


def play_episode(env: StrikeEnv, params: EnvParams, puck_xy,
                 policy_fn: Callable[[EnvState], int], max_steps: int | None = None) -> Episode:
    """Play `policy_fn` (EnvState -> grid action, a JAX function) from a layout until the
    episode ends, or after `max_steps` steps: the recorded rollout (`env.rollout`), jitted once
    per policy function. The policy sees the state rebuilt from the observation (time 0)."""
    del env  # the rollout is the pure env's; params carry everything that differs between envs
    return record_episode(params, puck_xy, OnState(policy_fn), max_steps=max_steps)


def episode_frames(params: EnvParams, ep: Episode, size: int = DEFAULT_WIDTH,
                   follow_through: bool = True) -> list[np.ndarray]:
    """Frames of a played episode; after a strike, `follow_through` adds the puck's flight along
    its path to the goal line (at the env's dt, at most 100 frames) with the mallet at rest."""
    trail = ep.mallet_trail
    path = puck_path(params, ep.strike_pos, ep.strike_vel) if ep.strike else None
    frames = []
    for t, s in enumerate(ep.states):
        struck = ep.strike and t == len(ep.states) - 1
        frames.append(render_frame(params, s, trail=trail[: t + 1],
                                   path=path if struck else None, size=size))
    if follow_through and ep.strike:
        cross = jax.device_get(_crossing(ep.strike_pos.astype(np.float32),
                                         ep.strike_vel.astype(np.float32), params))
        dt = float(params.dt)
        t_end = float(cross.time) if bool(cross.crosses) else 40 * dt
        n = int(min(np.ceil(t_end / dt), 100))
        times = np.minimum(dt * np.arange(1, n + 1), t_end).astype(np.float32)
        if n:
            pts, vels = jax.device_get(_fly_many(ep.strike_pos.astype(np.float32),
                                                 ep.strike_vel.astype(np.float32), times, params))
            last = ep.states[-1]
            for i in range(n):
                s = last.replace(puck_pos=pts[i], puck_vel=vels[i])
                frames.append(render_frame(params, s, trail=trail, path=path, size=size,
                                           label=f"step {int(last.time)} (flight)"))
    return frames


def rollout_frames(env: StrikeEnv, params: EnvParams, puck_xy,
                   policy_fn: Callable[[EnvState], int], max_steps: int | None = None,
                   size: int = DEFAULT_WIDTH, follow_through: bool = True) -> list[np.ndarray]:
    """Play `policy_fn` from the layout `puck_xy` and return the frames ([H, W, 3] uint8)."""
    ep = play_episode(env, params, puck_xy, policy_fn, max_steps=max_steps)
    return episode_frames(params, ep, size=size, follow_through=follow_through)


def episode_gif(env: StrikeEnv, params: EnvParams, puck_xy,
                policy_fn: Callable[[EnvState], int], path, fps: float | None = None,
                max_steps: int | None = None, size: int = DEFAULT_WIDTH) -> Path:
    """Play an episode from `puck_xy` and write it as a GIF (real time by default: fps = 1/dt)."""
    frames = rollout_frames(env, params, puck_xy, policy_fn, max_steps=max_steps, size=size)
    return write_gif(frames, path, fps=fps if fps is not None else 1.0 / float(params.dt))
