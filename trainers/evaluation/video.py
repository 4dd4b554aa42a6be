"""One episode as a GIF: the road rendered headless, the planned waypoints on it, and a panel with
the decision and the experts' routing weights (`expertad-eval-env --video OUT.gif`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from PIL import Image, ImageDraw

from envs.simulator import route_pixels
from expertad.contract import ACTION_NAMES
from trainers.evaluation.metrics import expert_names_for
from trainers.evaluation.rollout import EpisodeTask, Frame, PolicySpec, run_episode

__all__ = ["draw_frame", "write_video"]

WAYPOINT_COLOUR = (255, 0, 200)  # magenta


def draw_frame(frame: Frame, waypoint_pixels: Sequence[tuple[int, int]], label: str,
               expert_names: Sequence[str]) -> np.ndarray:
    """The rendered image with the planned waypoints drawn on the road, and a panel below it with
    the decision and one bar per expert (routing weight; selected experts filled, their weight written).

    waypoint_pixels: the ego's pixel then the waypoints' (`envs.simulator.route_pixels`); [] draws none.
    """
    road = Image.fromarray(np.asarray(frame.image, dtype=np.uint8)).convert("RGB")
    n = len(expert_names)  # fixed per video, so every frame has the same size
    weights = list(frame.expert_weights) or [0.0] * n
    panel = 18 + (46 if n else 0)
    image = Image.new("RGB", (road.width, road.height + panel), (20, 20, 20))
    image.paste(road, (0, 0))
    draw = ImageDraw.Draw(image)
    if waypoint_pixels:
        draw.line(list(waypoint_pixels), fill=WAYPOINT_COLOUR, width=2)
        for px, py in waypoint_pixels[1:]:
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=WAYPOINT_COLOUR)
    action = ACTION_NAMES[frame.action] if frame.action is not None else "episode end"
    top = road.height
    draw.text((4, top + 3), f"{label}   t = {frame.t:.0f} s   action: {action}", fill=(255, 255, 255))
    if n:
        slot = road.width // n
        for i, w in enumerate(weights[:n]):
            x0, x1 = i * slot + 3, (i + 1) * slot - 3
            y0, y1 = top + 18, top + panel - 14
            draw.rectangle([x0, y0, x1, y1], outline=(160, 160, 160))
            if w > 0:
                draw.rectangle([x0, y1 - int((y1 - y0) * min(w, 1.0)), x1, y1], fill=(255, 160, 0))
                draw.text((x0 + 2, y0 + 1), f"{w:.2f}", fill=(255, 255, 255))
            draw.text((x0, y1 + 1), expert_names[i][:12], fill=(200, 200, 200))
    return np.asarray(image)


def write_video(policy: PolicySpec, scenario: str, seed: int, overrides: dict[str, Any], deterministic: bool,
                path: str | os.PathLike) -> int:
    """Render one episode headless into a GIF (two frames per second); returns the number of frames."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    images: list[Any] = []
    names: list[str] = []

    def overlay(frame: Frame, uw) -> None:
        if frame.expert_weights and not names:
            names.extend(expert_names_for(len(frame.expert_weights)))
        images.append(draw_frame(frame, route_pixels(uw, frame.waypoints_world), policy.label, names))

    task = EpisodeTask(policy, scenario, seed, tuple(sorted(overrides.items())), deterministic)
    run_episode(task, on_frame=overlay)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, images, duration=500, loop=0)  # [ms per frame]
    return len(images)
