"""Virtual endoscopy along a planned path (paper 2, IV): the airway surface (marching cubes, scikit-image)
rendered off-screen by VTK with no GPU and no display, from a camera at each path point looking at a point
ahead with the endoscope's view angle; frames as PNG, an animated GIF and a contact sheet.

Rendering backend: EGL with Mesa's software rasteriser (Debian's libegl1, libegl-mesa0, libgl1-mesa-dri;
tools/debian-packages.txt). ``VTK_DEFAULT_OPENGL_WINDOW`` is set to ``vtkEGLRenderWindow`` before VTK is
imported, so VTK never tries X (which crashes with no display).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from raess.planning.planner import Plan

DEFAULT_VIEW_ANGLE_DEG = 70.0  # a 0-degree sinus endoscope's field of view is typically 70-90 degrees


def _vtk():
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import vtk
    from vtk.util import numpy_support

    return vtk, numpy_support


def airway_surface(plan: Plan, margin_mm: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes surface (vertices in CT mm (x, y, z), triangles) of the airway around the path."""
    from skimage.measure import marching_cubes

    v = plan.volume
    sp = np.asarray(v.spacing_zyx)
    pz = np.asarray(plan.path_mm)[:, ::-1] - np.asarray(v.origin)[::-1]
    lo = np.maximum(np.floor((pz.min(0) - margin_mm) / sp).astype(int), 0)
    hi = np.minimum(np.ceil((pz.max(0) + margin_mm) / sp).astype(int) + 1, np.asarray(plan.grid.airway.shape))
    sub = plan.grid.airway[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]].astype(np.float32)
    verts, faces, _, _ = marching_cubes(sub, 0.5, spacing=tuple(sp))  # open where the crop cuts the airway
    verts = verts + lo * sp  # back to the full volume's frame
    return verts[:, ::-1] + np.asarray(v.origin), faces


def _polydata(vtk, nps, verts: np.ndarray, faces: np.ndarray):
    pts = vtk.vtkPoints()
    pts.SetData(nps.numpy_to_vtk(np.ascontiguousarray(verts, np.float64), deep=True))
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    conn = np.ascontiguousarray(faces, np.int64).ravel()
    cells.SetData(nps.numpy_to_vtkIdTypeArray(offsets, deep=True), nps.numpy_to_vtkIdTypeArray(conn, deep=True))
    poly = vtk.vtkPolyData()
    poly.SetPoints(pts)
    poly.SetPolys(cells)
    normals = vtk.vtkPolyDataNormals()
    normals.SetInputData(poly)
    normals.SplittingOff()
    normals.Update()
    return normals.GetOutput()


def camera_poses(path_mm: np.ndarray, n_frames: int, look_ahead_mm: float = 3.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(position, focal point) along the path: evenly spaced in arc length, looking at the point
    ``look_ahead_mm`` further on (the next point of the path at the end)."""
    p = np.asarray(path_mm, float)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    total = cum[-1]

    def at(s: float) -> np.ndarray:
        s = min(max(s, 0.0), total)
        return np.array([np.interp(s, cum, p[:, k]) for k in range(3)])

    poses = []
    for s in np.linspace(0.0, max(total - 1e-6, 0.0), n_frames):
        pos = at(s)
        focal = at(s + look_ahead_mm) if s + look_ahead_mm <= total else pos + (p[-1] - p[-2])
        if np.linalg.norm(focal - pos) < 1e-6:
            focal = pos + (p[-1] - p[0])
        poses.append((pos, focal))
    return poses


def render_flythrough(
    plan: Plan,
    out_dir: str | Path,
    n_frames: int = 48,
    size: tuple[int, int] = (320, 240),
    view_angle_deg: float = DEFAULT_VIEW_ANGLE_DEG,
) -> dict[str, Path]:
    """Render the fly-through; returns the written files (frames folder, animation, contact sheet)."""
    from PIL import Image, ImageDraw

    vtk, nps = _vtk()
    out = Path(out_dir)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    verts, faces = airway_surface(plan)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputData(_polydata(vtk, nps, verts, faces))
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    prop = actor.GetProperty()
    prop.SetColor(0.93, 0.62, 0.55)  # mucosa
    prop.SetSpecular(0.3)
    prop.SetSpecularPower(20)
    prop.BackfaceCullingOff()
    ren = vtk.vtkRenderer()
    ren.AddActor(actor)
    ren.SetBackground(0.05, 0.02, 0.02)
    ren.LightFollowCameraOn()  # the headlight: the endoscope's own light
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(*size)
    win.AddRenderer(ren)
    cam = ren.GetActiveCamera()
    cam.SetViewAngle(view_angle_deg)
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.ShouldRerenderOff()
    images: list[Image.Image] = []
    poses = camera_poses(plan.path_mm, n_frames)
    for k, (pos, focal) in enumerate(poses):
        cam.SetPosition(*pos)
        cam.SetFocalPoint(*focal)
        d = focal - pos
        up = np.cross(d, [1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 * np.linalg.norm(d) else np.cross(d, [0.0, 1.0, 0.0])
        cam.SetViewUp(*up)
        cam.SetClippingRange(0.05, 200.0)
        win.Render()
        grab.Modified()
        grab.Update()
        img = grab.GetOutput()
        w, h, _ = img.GetDimensions()
        rgb = nps.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, 3)[::-1]
        im = Image.fromarray(np.ascontiguousarray(rgb))
        im.save(frames_dir / f"frame_{k:04d}.png")
        images.append(im)
    win.Finalize()
    anim = out / "flythrough.gif"
    images[0].save(anim, save_all=True, append_images=images[1:], duration=120, loop=0)
    sheet = out / "contact_sheet.png"
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.path_mm, axis=0), axis=1))])
    cols = 6
    tw, th = size[0] // 2, size[1] // 2
    rows = (len(images) + cols - 1) // cols
    canvas = Image.new("RGB", (cols * tw, rows * (th + 14)), "white")
    draw = ImageDraw.Draw(canvas)
    for k, im in enumerate(images):
        x, y = (k % cols) * tw, (k // cols) * (th + 14)
        canvas.paste(im.resize((tw, th)), (x, y))
        s = k * cum[-1] / max(len(images) - 1, 1)
        draw.text((x + 3, y + th + 1), f"#{k}  {s:.0f}/{cum[-1]:.0f} mm", fill="black")
    canvas.save(sheet)
    return {"frames": frames_dir, "animation": anim, "contact_sheet": sheet}
