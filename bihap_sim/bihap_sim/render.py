"""Offscreen pictures of the hand and cube (MuJoCo renderer, OSMesa or EGL).

``render_png(path, seed=..., yaw=..., goal_yaw=...)`` writes one frame. Without a GL backend
(no ``libosmesa6``/EGL), :func:`render_png` raises :class:`RenderUnavailable` with a one-line
reason and callers continue without pictures.
"""
from __future__ import annotations

import os
from pathlib import Path


class RenderUnavailable(RuntimeError):
    """No offscreen GL backend could be used."""


def render_frame(seed: int = 0, yaw: float | None = 0.0, goal_yaw: float | None = 0.5,
                 width: int = 480, height: int = 480):
    """An RGB frame (H, W, 3, uint8) of the hand holding the cube, goal cube shown beside it."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    try:
        from bihap_sim.hand_sim import HandSim  # noqa: PLC0415 - lazy: MUJOCO_GL must be set before MuJoCo loads

        sim = HandSim(render_mode="rgb_array", width=width, height=height)
        sim.reset(seed=seed, initial_yaw=yaw, goal_yaw=goal_yaw)
        frame = sim.render()
        sim.close()
    except Exception as exc:  # noqa: BLE001 - GL errors come in many types
        raise RenderUnavailable(f"no offscreen GL backend ({os.environ['MUJOCO_GL']}): {exc}") from exc
    return frame


def render_png(path: str | Path, **kwargs) -> Path:
    """Render one frame (see :func:`render_frame`) to a PNG file."""
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.image as mpimg  # noqa: PLC0415 - lazy: matplotlib is slow to import

    frame = render_frame(**kwargs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mpimg.imsave(path, frame)
    return path


if __name__ == "__main__":  # pragma: no cover
    import sys

    out = render_png(sys.argv[1] if len(sys.argv) > 1 else "hand.png")
    print(out)
