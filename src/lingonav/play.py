"""``lingonav sim play``: watch an agent walk a shortest path, egocentric view beside the map.

A command of the top layer: it drives an agent (:class:`lingonav.agents.baselines.ExpertAgent`)
through a task's episode loop (:func:`lingonav.tasks.loop.run_episodes`) and the simulator's
renderer, so it sits above all of them (``[tool.importlinter]`` in ``pyproject.toml``);
:mod:`lingonav.sim` holds only the simulators. ``lingonav.cli`` registers it as the ``sim``
group.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np


def play(
    scene_path: str, out: str, *, seed: int = 0, size: int = 128, fps: int = 8, max_frames: int = 200,
    hfov_deg: float = 90.0,
) -> Path:
    """Write a GIF (or MP4 when ``out`` ends in .mp4 and ffmpeg is installed) of the expert walking
    a random PointNav episode of the scene: RGB and depth beside the top-down map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    from lingonav.agents.baselines import ExpertAgent
    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.tasks.loop import Step, run_episodes
    from lingonav.tasks.pointnav import PointNavBatch, PointNavConfig, sample_pointnav_episodes
    from lingonav.world.io import load_scene
    from lingonav.world.topdown import plot_topdown

    from lingonav.errors import FormatError, OptionError

    for name, v, lo, hi in (("--size", size, 16, 1024), ("--fps", fps, 1, 60), ("max_frames", max_frames, 1, 100_000)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
            raise OptionError(name, f"must be an integer within {lo}..{hi}, got {v!r}")
    if not (isinstance(hfov_deg, (int, float)) and 1.0 <= hfov_deg <= 179.0):
        raise OptionError("hfov_deg", f"must be within 1..179 degrees, got {hfov_deg!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise OptionError("--seed", f"must be a non-negative integer, got {seed!r}")
    if Path(out).suffix.lower() not in (".gif", ".mp4"):
        raise OptionError("--out", f"expected a .gif or .mp4 file, got {out!r}")
    if Path(out).suffix.lower() == ".mp4" and not animation.FFMpegWriter.isAvailable():
        raise OptionError("--out", "writing .mp4 needs ffmpeg on the PATH; install it or write a .gif")
    scene = load_scene(scene_path)
    cfg = PointNavConfig(turn_angle_deg=10.0, min_geodesic=4.0)
    try:
        episode = sample_pointnav_episodes(scene, 1, seed=seed, config=cfg)[0]
    except ValueError as e:
        if isinstance(e, (FormatError, OptionError)):
            raise
        raise FormatError(f"no walk to show in this scene ({e})", path=scene_path) from None
    batch = PointNavBatch({scene.id: scene}, 1, config=cfg)
    batch.load(0, episode)  # for the start pose; run_episodes loads it again
    poses: list[Any] = [batch.pose(0)]
    actions: list[int] = []

    def record(step: Step) -> list[int]:
        actions.append(int(step.actions[0]))
        poses.append(batch.pose(0))
        return [0] if len(poses) >= max_frames else []

    for _ in run_episodes(batch, ExpertAgent(), [episode], on_step=record):
        pass
    renderer = Renderer(scene, RenderConfig(width=size, height=size, hfov_deg=hfov_deg, camera_height=1.25,
                                            outputs=("rgb", "depth")))
    pos = np.array([p[0] for p in poses])
    frames = renderer.render(pos, np.array([p[1] for p in poses]), np.array([p[2] for p in poses]))

    fig = plt.figure(figsize=(11, 4.2), dpi=90)
    ax_rgb = fig.add_axes((0.01, 0.12, 0.26, 0.78))
    ax_depth = fig.add_axes((0.28, 0.12, 0.26, 0.78))
    ax_map = fig.add_axes((0.57, 0.05, 0.42, 0.9))
    plot_topdown(scene, ax_map, goal=episode.goal_position, show_graph=False, show_labels=True, title="")
    ax_map.get_legend() and ax_map.get_legend().remove()
    (trail,) = ax_map.plot([], [], color="#2980b9", lw=2, zorder=20)
    arrow: list[Any] = []
    im_rgb = ax_rgb.imshow(frames["rgb"][0])
    im_depth = ax_depth.imshow(frames["depth"][0], cmap="viridis", vmin=0, vmax=float(np.percentile(frames["depth"], 99)))
    for ax, title in ((ax_rgb, "RGB"), (ax_depth, "depth")):
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(title, fontsize=9)
    caption = fig.text(0.28, 0.04, "", ha="center", fontsize=9)
    names = {0: "STOP", 1: "FORWARD", 2: "TURN LEFT", 3: "TURN RIGHT", 4: "LOOK UP", 5: "LOOK DOWN"}

    def draw(k: int) -> list[Any]:
        im_rgb.set_data(frames["rgb"][k])
        im_depth.set_data(frames["depth"][k])
        trail.set_data(pos[: k + 1, 0], pos[: k + 1, 1])
        for a in arrow:
            a.remove()
        arrow.clear()
        h = poses[k][1]
        arrow.append(ax_map.arrow(pos[k, 0], pos[k, 1], 0.5 * np.sin(h), 0.5 * np.cos(h), width=0.08,
                                  color="#e74c3c", zorder=21))
        act = names.get(actions[k], "?") if k < len(actions) else "done"
        caption.set_text(f"step {k}/{len(actions)}   next action: {act}")
        return [im_rgb, im_depth, trail, caption, *arrow]

    anim = animation.FuncAnimation(fig, draw, frames=len(poses), blit=False)
    out_path = Path(out)
    from lingonav.outdir import check_output_dir

    check_output_dir(out_path.parent if str(out_path.parent) else ".")
    writer = animation.FFMpegWriter(fps=fps) if out_path.suffix == ".mp4" else animation.PillowWriter(fps=fps)
    anim.save(out_path, writer=writer)
    plt.close(fig)
    return out_path


def _play(args: argparse.Namespace) -> int:
    from lingonav.ui import console

    p = play(args.scene, args.out, seed=args.seed, size=args.size, fps=args.fps)
    console().print(f"wrote {p}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "play",
        help="animate the expert walking a shortest path",
        description="Write a GIF (or .mp4 with ffmpeg) of the shortest-path expert walking a random PointNav "
        "episode of SCENE: its egocentric RGB and depth beside the top-down map.",
    )
    from lingonav.argtypes import MAX_SEED, existing_file, integer, output_file_of

    p.add_argument("scene", type=existing_file, help="scene .json written by `lingonav world generate`")
    p.add_argument("--out", type=output_file_of(".gif", ".mp4"), default="walk.gif", help="output .gif or .mp4 (default walk.gif)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="which episode (default 0)")
    p.add_argument("--size", type=integer(16, 1024), default=128, help="view size in pixels, 16..1024 (default 128)")
    p.add_argument("--fps", type=integer(1, 60), default=8, help="frames per second, 1..60 (default 8)")
    p.set_defaults(func=_play)
