"""mp4 videos of a replayed gait or a steered walk (any ``Trajectory``), drawn by MuJoCo's offscreen renderer and encoded with PyAV (H.264).

Headless Linux machines render through EGL (``MUJOCO_GL=egl``, which the command line chooses when
no display is present, EGL can be loaded and MUJOCO_GL is unset: ``spider_mjx.viz.gl``);
``osmesa`` is the software fallback.
The camera follows the cephalothorax over a checkered floor (10 cm squares) so that progress is
visible; the spider is drawn from its model's :class:`~spider_mjx.models.Drawing` (spheres and
capsules), its feet red while on the ground.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import mujoco
import numpy as np

from spider_mjx import files
from spider_mjx.models import SpiderModel, Trajectory

FLOOR_SQUARE_M = 0.1
FOOT_ON_GROUND_RGBA = np.array([0.85, 0.2, 0.15, 1.0], np.float32)


class VideoUnavailable(RuntimeError):
    """This machine cannot write an mp4 (no PyAV, or no working MuJoCo offscreen renderer)."""


OTHER_BACKENDS = "MUJOCO_GL=egl (a GPU's or Mesa's EGL) or MUJOCO_GL=osmesa (software) may work instead"


def check_available(width: int, height: int) -> None:
    """Raise VideoUnavailable (one sentence) unless an mp4 of this size can be rendered and encoded here."""
    try:
        import av
    except ImportError:
        raise VideoUnavailable("writing an mp4 needs PyAV: pip install 'spider-mjx[video]'.") from None
    if "libx264" not in av.codecs_available:
        raise VideoUnavailable("this PyAV build has no libx264 encoder for the mp4.")
    backend = os.environ.get("MUJOCO_GL") or "glfw"
    if not hasattr(mujoco, "Renderer"):
        raise VideoUnavailable(f"MuJoCo's renderer could not be loaded with MUJOCO_GL={backend} (is PyOpenGL installed?).")
    scene_model = _scene_spec(width, height).compile()
    try:
        mujoco.Renderer(scene_model, height, width).close()
    except Exception as err:  # noqa: BLE001 - every GL failure means the same thing to the user
        raise VideoUnavailable(f"MuJoCo's offscreen renderer does not work here with MUJOCO_GL={backend} "
                               f"({type(err).__name__}); {OTHER_BACKENDS}.") from None


def _scene_spec(width: int, height: int):
    """An empty world with a checkered floor, a light and an offscreen buffer of this size."""
    spec = mujoco.MjSpec()
    spec.add_texture(name="floor_grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     width=256, height=256, rgb1=[0.82, 0.85, 0.88], rgb2=[0.68, 0.71, 0.75])
    # A plane's texture repeats once per 2 x 2 checks per unit length times texrepeat.
    material = spec.add_material(name="floor_grid", texrepeat=[0.5 / FLOOR_SQUARE_M] * 2, texuniform=True,
                                 reflectance=0.05)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_grid"
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    # The default grey: a geom's own colour would hide the material.
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor_grid",
                            rgba=[0.5, 0.5, 0.5, 1.0])
    spec.visual.global_.offwidth = max(width, spec.visual.global_.offwidth)
    spec.visual.global_.offheight = max(height, spec.visual.global_.offheight)
    return spec


def frame_ticks(ticks: int, tick_s: float, fps: float) -> np.ndarray:
    """The tick shown in each video frame: every 1/fps seconds of simulated time from the first tick."""
    frame_times = np.arange(0.0, ticks * tick_s - 1e-9, 1.0 / fps)
    return np.minimum(np.round(frame_times / tick_s).astype(int), ticks - 1)


def _add_geom(scene, geom_type, size, pos, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        raise RuntimeError("the renderer's scene is full; raise its max_geom.")
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], geom_type, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                        np.eye(3).ravel(), rgba)
    scene.ngeom += 1


def _add_capsule(scene, start, end, radius: float, rgba) -> None:
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), rgba)
    mujoco.mjv_connector(scene.geoms[scene.ngeom - 1], mujoco.mjtGeom.mjGEOM_CAPSULE, radius,
                         np.asarray(start, np.float64), np.asarray(end, np.float64))


def _camera(lookat, span_m: float):
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance = 2.2 * span_m
    camera.azimuth, camera.elevation = 120.0, -25.0
    return camera


def render_frames(model: SpiderModel, trajectory: Trajectory, width: int, height: int, fps: float):
    """Yield (height, width, 3) uint8 frames of ``model``'s ``trajectory`` at ``fps`` (settle phase included)."""
    ticks = frame_ticks(len(trajectory.time_s), model.config.tick_s, fps)
    scene_model = _scene_spec(width, height).compile()
    points, contact = np.asarray(trajectory.points_m), np.asarray(trajectory.foot_contact)
    body_path = np.asarray(trajectory.body_position_m)
    span = float(np.ptp(points[0, :, :2], axis=0).max())
    data = mujoco.MjData(scene_model)
    renderer = mujoco.Renderer(scene_model, height, width)
    try:
        for t in ticks:
            mujoco.mj_forward(scene_model, data)
            renderer.update_scene(data, _camera(body_path[t], span))
            for light in renderer.scene.lights[: renderer.scene.nlight]:
                light.pos[:2] = body_path[t][:2]  # shadows are drawn around the light: keep it above the spider
            _draw(renderer.scene, model.drawing, points[t], contact[t])
            yield renderer.render()
    finally:
        renderer.close()


def _draw(scene, drawing, points: np.ndarray, feet_on_ground: np.ndarray) -> None:
    """A drawing's spheres and capsules at one frame's points; feet on the ground in red."""
    rgba = np.array(drawing.point_rgba, np.float32)
    rgba[drawing.foot_points[feet_on_ground]] = FOOT_ON_GROUND_RGBA
    for (start, end), radius, colour in zip(drawing.segments, drawing.segment_radii_m, drawing.segment_rgba):
        _add_capsule(scene, points[start], points[end], float(radius), np.asarray(colour, np.float32))
    for point in np.flatnonzero(drawing.point_radii_m > 0):
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [drawing.point_radii_m[point], 0, 0], points[point], rgba[point])


def write_mp4(path: Path, model, trajectory: Trajectory, width: int = 640, height: int = 480, fps: int = 30) -> int:
    """Render ``model``'s ``trajectory`` (a replay, or a steered walk) into an H.264 mp4 at ``path`` (written
    atomically); returns the frame count."""
    import av

    buffer = io.BytesIO()
    frames = 0
    with av.open(buffer, mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for image in render_frames(model, trajectory, width, height, fps):
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
            frames += 1
        container.mux(stream.encode())
    files.atomic_write_bytes(Path(path), buffer.getvalue())
    return frames
